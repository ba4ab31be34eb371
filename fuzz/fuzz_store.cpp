// libFuzzer harness: the episode store reader, as `pace data validate` drives it (open with
// the contained metadata walk, list the index, read every episode, check every invariant).
// Any outcome but a report or a pace::Error is a finding: a signal in this process, another
// exception type, a hang (libFuzzer's -timeout).
#include <cstddef>
#include <cstdint>

#include "data/validation.h"
#include "fuzz_support.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string& path = pace::fuzz::write_input(data, size, "store.h5");
  try {
    pace::ValidationReport report = pace::validate_store(path);
    (void)report;
  } catch (const pace::Error&) {
  }
  return 0;
}
