#pragma once
// A frozen visual feature encoder: the CPU stand-in for the image part of the paper's E_v.
//
// Deviation from the paper (documented in README "Deviations"): the paper's E_v is a
// trainable visual backbone (pi0.5's SigLIP) trained with the critic. Training a CNN end to
// end with the critic on every round's images costs ~800 s on this 2-core CPU (issue 10), so
// here a small convolutional autoencoder is trained once, self-supervised (pixel
// reconstruction, no privileged simulator state in its objective or its input), on the
// camera frames of the pretraining corpus; it is then frozen, its bottleneck computed once
// per frame and stored as `obs/features` [T, feature_dim]. The trainable part of E_v is the
// critic's own projection of `features` (nn/observation_encoder.h) with proprioception and
// the instruction, as for any other key.
//
// Torch-free header: the loop and the CLI hold it by value; the model lives in the .cpp.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/config.h"
#include "core/config_fields.h"
#include "core/error.h"
#include "core/progress.h"
#include "data/nd_array.h"

namespace pace::nn {

struct VisualFeatureConfig {
  std::string image_key = "agentview_rgb";  // the camera whose frames are encoded
  int feature_dim = 32;                     // bottleneck width = width of obs/features
  int channels = 16;                        // widest convolution (the first has channels / 2)
  int steps = 1500;                         // optimiser steps of the reconstruction objective
  int batch_size = 64;
  double lr = 1e-3;
  int frame_stride = 2;  // every frame_stride-th frame of each training episode is used
  int64_t seed = 0;
  int threads = 1;  // LibTorch intra-op threads while training and encoding

  template <class V>
  void fields(V& v) {
    using namespace config_fields;
    v("image_key", image_key, Any{}, kArchitecture);
    v("feature_dim", feature_dim, Positive{}, kArchitecture);
    v("channels", channels, AtLeast{2}, kArchitecture);
    v("steps", steps, Positive{});
    v("batch_size", batch_size, Positive{});
    v("lr", lr, Positive{});
    v("frame_stride", frame_stride, Positive{});
    v("seed", seed);
    v("threads", threads, Positive{});
  }
  void overlay(ConfigSection& section);  // the fields above; unknown keys are left to finish()
};

struct VisualFeatureTrainSummary {
  int64_t frames = 0;          // training frames after the stride
  int64_t image_size = 0;      // H = W
  double first_loss = 0.0;     // reconstruction MSE (pixels in [0,1]) of the first batch
  double final_loss = 0.0;     // mean over the last 100 steps
  double held_out_loss = 0.0;  // MSE on every 10th training episode's frames, never trained on
  double seconds = 0.0;
};

class VisualFeatureEncoder {
 public:
  // Trains on the `config.image_key` frames of every episode of `stores`. pace::Error when a
  // store lacks the key, image sizes differ, or the size is not a multiple of 8 in 8..128.
  static VisualFeatureEncoder train(const std::vector<std::string>& stores, const VisualFeatureConfig& config,
                                    bool progress, VisualFeatureTrainSummary* summary = nullptr);
  static VisualFeatureEncoder load(const std::string& path);  // pace::Error naming the file
  void save(const std::string& path) const;                   // atomic

  const VisualFeatureConfig& config() const;
  int64_t image_size() const;
  // The frames [N, H, W, 3] uint8 of `config().image_key` -> features [N, feature_dim].
  // pace::Error naming `where` when the frames' shape is not the one the encoder was trained on.
  NdArray<float> encode(const NdArray<uint8_t>& frames, const ErrorContext& where = {}) const;

 private:
  struct Impl;
  std::shared_ptr<Impl> impl_;
};

struct FeatureStoreSummary {
  int64_t episodes = 0;
  int64_t frames = 0;
};

// Copies the store `in` to `out` (may be the same path; written atomically) with
// obs/features added to every episode: the encoder's features of its image key. With
// `keep_images` false every image key is dropped from the copy. pace::Error naming the
// file and episode when an episode lacks the image key or its frames do not fit the encoder;
// then nothing is written.
FeatureStoreSummary add_visual_features(const VisualFeatureEncoder& encoder, const std::string& in,
                                        const std::string& out, bool keep_images, ProgressBar* progress = nullptr);

}  // namespace pace::nn
