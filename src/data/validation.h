#pragma once
// Whole-file validation for `pace data validate`: every invariant of the store, every
// problem reported (not just the first), each as one line naming file, demo and key.
#include <string>
#include <vector>

namespace pace {

struct ValidationReport {
  std::vector<std::string> problems;
  int64_t episodes_checked = 0;
  int64_t frames_checked = 0;
  bool ok() const { return problems.empty(); }
};

ValidationReport validate_store(const std::string& path);

}  // namespace pace
