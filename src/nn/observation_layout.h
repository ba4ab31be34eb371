#pragma once
// Which observation keys a learned model reads, with their per-frame shapes. Torch-free so
// that checkpoints can be checked against a store without LibTorch. A model's layout is
// stored in its checkpoint; data that does not offer the same keys and shapes is refused.
#include <cstdint>
#include <string>
#include <vector>

#include "core/error.h"
#include "data/episode_store.h"

namespace pace::nn {

struct ObservationLayout {
  std::vector<ObsKeyInfo> keys;  // sorted by key name
  bool instruction = true;       // the episode's instruction is an input too

  bool has(const std::string& key) const;
  const ObsKeyInfo& at(const std::string& key) const;  // pace::Error when absent
  std::vector<std::string> key_names() const;
  std::string to_json() const;
  static ObservationLayout from_json(const std::string& json);
};

// The layout for a store whose episodes offer `available` keys: every requested key (each
// must exist, else a pace::Error naming it and `where`), or all available keys when
// `requested` is empty.
ObservationLayout choose_observation_layout(const std::vector<ObsKeyInfo>& available,
                                            const std::vector<std::string>& requested, bool instruction,
                                            const ErrorContext& where);

// Every key of the layout must be offered with the same per-frame shape and type; extra
// keys in the data are fine. Violations are one pace::Error naming the key and `where`.
void check_observation_layout(const ObservationLayout& layout, const std::vector<ObsKeyInfo>& available,
                              const ErrorContext& where);

// The instruction as word ids for a learned embedding: lower-cased alphanumeric words,
// each hashed (FNV-1a, 64 bit) into 1..vocab_size; 0 pads to max_words. Hashing keeps the
// vocabulary open (any instruction works, no dictionary to ship) at the price of rare
// collisions, which a 1024-bucket table makes harmless for LIBERO-sized instruction sets.
std::vector<int64_t> instruction_word_ids(const std::string& instruction, int64_t vocab_size, int64_t max_words);

}  // namespace pace::nn
