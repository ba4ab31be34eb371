#pragma once
// The settings of the observation encoder (nn/observation_encoder.h) that the critic's E_v
// and the policy share: which keys it reads and how wide its branches are. Its output width
// belongs to the owner (the critic's frame_dim, the policy's obs_dim). Torch-free.
#include <string>
#include <vector>

#include "core/config_fields.h"

namespace pace::nn {

struct EncoderConfig {
  std::vector<std::string> obs_keys;  // empty: every observation key of the data
  bool instruction = true;            // embed the episode's instruction
  int vector_hidden = 64;             // MLP hidden width for state-like keys
  int key_embed = 64;                 // per-key embedding width
  int image_channels = 32;            // widest CNN layer for *_rgb keys
  int instruction_vocab = 1024;       // hashed word buckets
  int instruction_dim = 16;
  int max_words = 16;

  // Every field fixes the encoder's weights: all are architecture (config_fields.h).
  template <class V>
  void fields(V& v) {
    using namespace config_fields;
    v("obs_keys", obs_keys, Any{}, kArchitecture);
    v("instruction", instruction, Any{}, kArchitecture);
    v("vector_hidden", vector_hidden, Positive{}, kArchitecture);
    v("key_embed", key_embed, Positive{}, kArchitecture);
    v("image_channels", image_channels, Positive{}, kArchitecture);
    v("instruction_vocab", instruction_vocab, Positive{}, kArchitecture);
    v("instruction_dim", instruction_dim, Positive{}, kArchitecture);
    v("max_words", max_words, Positive{}, kArchitecture);
  }
};

}  // namespace pace::nn
