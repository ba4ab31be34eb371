#pragma once
// Each config struct lists its fields once, in a member template
//
//   template <class V> void fields(V& v) {
//     v("obs_dim", obs_dim, Positive{}, kArchitecture);        // key, member, check, flags
//     v("lr", lr, Positive{});
//     v("guidance", named(guidance.kind, guidance_name, parse_guidance));  // an enum by name
//   }
//
// and the visitors below read that list: TomlOverlay (a [section] of a config file, with the
// checks), JsonWriter / JsonReader (checkpoints), and copy_fields (the fields with a flag, e.g.
// the architecture a continued policy keeps). A new field is one line; no visitor changes.
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>

#include "core/config.h"
#include "core/error.h"

namespace pace::config_fields {

// Checks applied when a config file sets the field (JSON from a checkpoint is trusted).
struct Any {};
struct Positive {};  // > 0
struct AtLeast {     // >= min (integers)
  int64_t min = 0;
};
struct InRange {  // [lo, hi], either end open on request
  double lo = 0.0, hi = 0.0;
  bool open_lo = false, open_hi = false;
};

// Flags of a field.
enum : unsigned {
  kNoFlags = 0,
  kArchitecture = 1u << 0,  // fixes the shape of the weights: a continued model keeps it
};

// An enum field, read and written by name.
template <class E>
struct Named {
  E& value;
  std::string (*to_name)(E);
  E (*parse)(const std::string&);
};
template <class E>
Named<E> named(E& value, std::string (*to_name)(E), E (*parse)(const std::string&)) {
  return {value, to_name, parse};
}

// Reads the fields from a config section; unknown keys are left for ConfigSection::finish.
class TomlOverlay {
 public:
  explicit TomlOverlay(ConfigSection& section) : s_(section) {}
  template <class T, class Check = Any>
  void operator()(const char* key, T& value, const Check& check = Check{}, unsigned = kNoFlags) {
    read(key, value, check);
  }
  template <class E, class Check = Any>
  void operator()(const char* key, Named<E> field, const Check& = Check{}, unsigned = kNoFlags) {
    std::string text = field.to_name(field.value);
    s_.read(key, text);
    try {
      field.value = field.parse(text);
    } catch (const Error& e) {
      s_.fail(key, e.message());  // the file and section.key, as every other bad value names them
    }
  }

 private:
  template <class T>
  void read(const char* key, T& value, const Any&) {
    s_.read(key, value);
  }
  template <class T>
  void read(const char* key, T& value, const Positive&) {
    s_.read_positive(key, value);
  }
  template <class T>
  void read(const char* key, T& value, const AtLeast& c) {
    s_.read_at_least(key, value, c.min);
  }
  // Seeds are unsigned in the structs and non-negative integers in a file.
  void read(const char* key, uint64_t& value, const AtLeast& c) {
    int64_t v = static_cast<int64_t>(value);
    s_.read_at_least(key, v, c.min < 0 ? 0 : c.min);
    value = static_cast<uint64_t>(v);
  }
  void read(const char* key, double& value, const InRange& c) {
    s_.read_in_range(key, value, c.lo, c.hi, c.open_lo, c.open_hi);
  }
  ConfigSection& s_;
};

// Writes the fields (with any of `only`'s flags, or all when `only` is 0) to a JSON object.
class JsonWriter {
 public:
  explicit JsonWriter(nlohmann::json& j, unsigned only = kNoFlags) : j_(j), only_(only) {}
  template <class T, class Check = Any>
  void operator()(const char* key, T& value, const Check& = Check{}, unsigned flags = kNoFlags) {
    if (wanted(flags)) j_[key] = value;
  }
  template <class E, class Check = Any>
  void operator()(const char* key, Named<E> field, const Check& = Check{}, unsigned flags = kNoFlags) {
    if (wanted(flags)) j_[key] = field.to_name(field.value);
  }

 private:
  bool wanted(unsigned flags) const { return only_ == kNoFlags || (flags & only_) != 0; }
  nlohmann::json& j_;
  unsigned only_;
};

// Reads the fields (as JsonWriter selects them) from a JSON object; a missing key or a value
// of the wrong type is a nlohmann::json exception for the caller to turn into a pace::Error.
class JsonReader {
 public:
  explicit JsonReader(const nlohmann::json& j, unsigned only = kNoFlags) : j_(j), only_(only) {}
  template <class T, class Check = Any>
  void operator()(const char* key, T& value, const Check& = Check{}, unsigned flags = kNoFlags) {
    if (wanted(flags)) j_.at(key).get_to(value);
  }
  template <class E, class Check = Any>
  void operator()(const char* key, Named<E> field, const Check& = Check{}, unsigned flags = kNoFlags) {
    if (wanted(flags)) field.value = field.parse(j_.at(key).get<std::string>());
  }

 private:
  bool wanted(unsigned flags) const { return only_ == kNoFlags || (flags & only_) != 0; }
  const nlohmann::json& j_;
  unsigned only_;
};

// The struct's fields as JSON (const: the writer only reads them).
template <class Config>
nlohmann::json fields_to_json(const Config& config, unsigned only = kNoFlags) {
  nlohmann::json j = nlohmann::json::object();
  JsonWriter writer(j, only);
  const_cast<Config&>(config).fields(writer);
  return j;
}

template <class Config>
void fields_from_json(Config& config, const nlohmann::json& j, unsigned only = kNoFlags) {
  JsonReader reader(j, only);
  config.fields(reader);
}

// Copies the fields with any of the flags `only` from `from` into `into`.
template <class Config>
void copy_fields(const Config& from, Config& into, unsigned only) {
  fields_from_json(into, fields_to_json(from, only), only);
}

}  // namespace pace::config_fields
