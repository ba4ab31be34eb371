#pragma once
// Name tables for enums that appear in configs, checkpoints and on the command line
// (critic variants, policy objectives, guidance kinds): one table per enum, and these two
// functions instead of a hand-written loop per direction.
#include <string>
#include <utility>
#include <vector>

#include "core/error.h"

namespace pace {

template <class Enum>
using EnumNames = std::vector<std::pair<Enum, std::string>>;

template <class Enum>
std::string enum_name(const EnumNames<Enum>& table, Enum value) {
  for (const auto& [v, name] : table) {
    if (v == value) return name;
  }
  return "unknown";
}

// An unknown name is a pace::Error listing the valid ones: "unknown <what> 'x' (valid: a, b)".
// `extra_valid` names accepted by the caller before the table (aliases) for the message.
template <class Enum>
Enum parse_enum_name(const EnumNames<Enum>& table, const std::string& name, const std::string& what,
                     const std::string& key, const std::string& extra_valid = "") {
  std::string valid;
  for (const auto& [v, n] : table) {
    if (n == name) return v;
    valid += (valid.empty() ? "" : ", ") + n;
  }
  if (!extra_valid.empty()) valid += ", " + extra_valid;
  throw Error("unknown " + what + " '" + name + "' (valid: " + valid + ")", {"", "", key});
}

}  // namespace pace
