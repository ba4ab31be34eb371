// libFuzzer harness: the labels reader (`pace policy train --labels`, `pace credit eval
// --labels`). Only a LabelsFile or a pace::Error may come out.
#include <cstddef>
#include <cstdint>

#include "data/labels_store.h"
#include "fuzz_support.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string& path = pace::fuzz::write_input(data, size, "labels.h5");
  try {
    pace::LabelsFile labels = pace::read_labels(path);
    (void)labels;
  } catch (const pace::Error&) {
  }
  return 0;
}
