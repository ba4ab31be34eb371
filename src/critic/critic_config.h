#pragma once
// Settings of the GLC-Critic (paper eq (3)-(9)) and its two-stage training: a plain struct
// with defaults, a TOML overlay (section [critic]) and JSON for checkpoints. Torch-free.
//
// Size cuts: the paper's E_v is SigLIP + Gemma features; the defaults here are a 64-wide
// frame encoder, a 2-layer / 4-head Transformer over a 17-frame window and 64-wide heads, so
// that a few thousand frames train in minutes on a 2-core CPU. The paper does not state its
// window radius, alpha_z, alpha_p or lambda; the defaults below are ours.
#include <cstdint>
#include <string>
#include <vector>

#include "core/config.h"
#include "core/config_fields.h"
#include "nn/encoder_config.h"
#include "targets/remaining_cost.h"

namespace pace {

// Ablations by configuration, not by copies of the code (paper, Table "critic ablation").
enum class CriticVariant {
  kFull,        // everything: TempEnc + motion -> phase, progress -> scalar correction
  kRaw,         // base critic F_theta only, C_hat = C_raw (the ReCAP critic)
  kNoTemporal,  // h_temp replaced by the single frame f_t
  kNoMotion,    // h_t = MLP_p(h_temp)
  kNoPhase,     // no phase head: p = sigmoid(W_p h), G sees [l_raw; p]
  kNoProgress,  // no progress head: G sees [l_raw; z]
};
std::string variant_name(CriticVariant variant);

// A task the critic has heads for.
struct CriticTask {
  int64_t task_id = -1;
  int64_t num_phases = 1;  // K_ph of this task
  std::string name;
};
CriticVariant parse_variant(const std::string& name);  // pace::Error listing the valid names

struct CriticConfig {
  CriticVariant variant = CriticVariant::kFull;
  CostConfig cost;                    // gamma and C_fail of the targets, eq (1)-(2)

  // Frame encoder E_v (the policy's kind, nn/encoder_config.h).
  nn::EncoderConfig encoder;
  int frame_dim = 64;                 // f_t width (also TempEnc's d_model)

  // Local temporal evidence, eq (3)-(4), and the phase / progress heads, eq (5).
  int window_radius = 8;      // r: the window is [f_{t-r} .. f_{t+r}]
  int temporal_layers = 2;
  int temporal_heads = 4;
  int temporal_ff = 128;
  int motion_dim = 64;        // MLP_m output
  int hidden_dim = 64;        // h_t width (MLP_p output)
  int phase_embed_dim = 8;    // E^(k) width
  double dropout = 0.0;       // in TempEnc; 0 keeps small-data fits deterministic and sharp

  // Base critic, eq (6), and scalar correction, eq (7).
  int num_bins = 201;         // B shared bins on [0,1]
  int base_hidden = 128;      // F_theta hidden width
  int correction_hidden = 64; // G_psi hidden width ("a lightweight MLP")
  double lambda = 1.0;        // C_hat = C_raw + lambda * Delta
  bool learn_lambda = false;  // train lambda with G_psi in stage 2

  // Training, eq (8)-(9).
  double alpha_z = 0.5;       // phase cross-entropy weight
  double alpha_p = 1.0;       // progress smooth-L1 weight
  double lr = 1e-3;           // AdamW, stage 1
  double stage2_lr = 1e-3;    // AdamW, stage 2
  double weight_decay = 1e-4;
  double grad_clip = 1.0;     // max gradient norm, 0 = off
  int stage1_epochs = 40;
  int stage2_epochs = 20;
  int patience = 5;           // epochs without validation improvement before stopping
  int chunk_len = 32;         // centres per training chunk (one contiguous piece of an episode)
  int chunks_per_batch = 8;   // chunks per optimiser step: 256 frames
  int eval_chunk_len = 64;    // centres per chunk when labelling / validating
  int eval_batch_frames = 512;  // centres per forward pass when labelling: larger batches fall out of cache
  double valid_fraction = 0.2;  // seeded per-task episode split when the store has no mask/valid
  int64_t seed = 0;
  int threads = 1;            // training: in-process shards of every batch (> 1); labelling: passes at once
  // Labelling (Critic::predict) on native kernels: the TempEnc as nn/temporal_encoder_kernel.h
  // (BLAS GEMMs and one fused pass per element-wise chain), the MLPs as nn::fused_mlp, padding
  // centres skipped (GlcCriticImpl::forward_labelling); false runs forward()'s LibTorch
  // operators, the reference. The two agree within float tolerance, not bit for bit
  // (tests/critic/test_critic_labelling.cpp). Training always runs the reference path. Not
  // architecture: a checkpoint without the key (written before it existed) labels on the
  // reference path, as it did.
  bool fused_kernels = false;

  bool uses_correction() const { return variant != CriticVariant::kRaw; }
  bool uses_temporal() const { return uses_correction() && variant != CriticVariant::kNoTemporal; }
  bool uses_motion() const { return uses_correction() && variant != CriticVariant::kNoMotion; }
  bool uses_phase() const { return uses_correction() && variant != CriticVariant::kNoPhase; }
  bool uses_progress() const { return uses_correction() && variant != CriticVariant::kNoProgress; }
  // Frames a chunk needs on each side of its centres: r for TempEnc, 1 for the motion branch.
  int context_radius() const;

  // Every field once: the TOML keys of [critic] and the checkpoint's JSON keys, with the
  // checks a config file must pass.
  template <class V>
  void fields(V& v) {
    using namespace config_fields;
    v("variant", named(variant, variant_name, parse_variant));
    v("gamma", cost.gamma, InRange{0.0, 1.0, true, false});
    v("c_fail", cost.c_fail);
    encoder.fields(v);
    v("frame_dim", frame_dim, Positive{});
    v("window_radius", window_radius, Positive{});
    v("temporal_layers", temporal_layers, Positive{});
    v("temporal_heads", temporal_heads, Positive{});
    v("temporal_ff", temporal_ff, Positive{});
    v("motion_dim", motion_dim, Positive{});
    v("hidden_dim", hidden_dim, Positive{});
    v("phase_embed_dim", phase_embed_dim, Positive{});
    v("dropout", dropout, InRange{0.0, 1.0, false, true});
    v("num_bins", num_bins, Positive{});
    v("base_hidden", base_hidden, Positive{});
    v("correction_hidden", correction_hidden, Positive{});
    v("lambda", lambda);
    v("learn_lambda", learn_lambda);
    v("alpha_z", alpha_z, InRange{0.0, 1e6});
    v("alpha_p", alpha_p, InRange{0.0, 1e6});
    v("lr", lr, Positive{});
    v("stage2_lr", stage2_lr, Positive{});
    v("weight_decay", weight_decay, InRange{0.0, 1e3});
    v("grad_clip", grad_clip, InRange{0.0, 1e9});
    v("stage1_epochs", stage1_epochs);
    v("stage2_epochs", stage2_epochs);
    v("patience", patience, Positive{});
    v("chunk_len", chunk_len, Positive{});
    v("chunks_per_batch", chunks_per_batch, Positive{});
    v("eval_chunk_len", eval_chunk_len, Positive{});
    v("eval_batch_frames", eval_batch_frames, Positive{});
    v("valid_fraction", valid_fraction, InRange{0.0, 1.0, false, true});
    v("seed", seed);
    v("threads", threads, Positive{});
    v("fused_kernels", fused_kernels);
  }

  // Reads [critic]; unknown keys and out-of-range values are pace::Errors naming the key.
  void overlay(ConfigSection& section);
  void validate() const;
  std::string to_json() const;
  static CriticConfig from_json(const std::string& json);
};

}  // namespace pace
