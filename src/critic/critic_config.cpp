#include "critic/critic_config.h"

#include <nlohmann/json.hpp>

#include "core/enum_names.h"
#include "core/error.h"

namespace pace {

namespace {
const EnumNames<CriticVariant> kVariantNames = {
    {CriticVariant::kFull, "full"},           {CriticVariant::kRaw, "raw"},
    {CriticVariant::kNoTemporal, "no-temporal"}, {CriticVariant::kNoMotion, "no-motion"},
    {CriticVariant::kNoPhase, "no-phase"},    {CriticVariant::kNoProgress, "no-progress"},
};
}  // namespace

std::string variant_name(CriticVariant variant) { return enum_name(kVariantNames, variant); }

CriticVariant parse_variant(const std::string& name) {
  return parse_enum_name(kVariantNames, name, "critic variant", "variant");
}

int CriticConfig::context_radius() const {
  if (!uses_correction()) return 0;
  int radius = uses_temporal() ? window_radius : 0;
  if (uses_motion()) radius = std::max(radius, 1);
  return radius;
}

void CriticConfig::overlay(ConfigSection& s) {
  std::string variant_text = variant_name(variant);
  s.read("variant", variant_text);
  variant = parse_variant(variant_text);
  s.read_in_range("gamma", cost.gamma, 0.0, 1.0, true, false);
  s.read("c_fail", cost.c_fail);
  s.read("obs_keys", obs_keys);
  s.read("instruction", instruction);
  s.read_positive("frame_dim", frame_dim);
  s.read_positive("vector_hidden", vector_hidden);
  s.read_positive("key_embed", key_embed);
  s.read_positive("image_channels", image_channels);
  s.read_positive("instruction_vocab", instruction_vocab);
  s.read_positive("instruction_dim", instruction_dim);
  s.read_positive("max_words", max_words);
  s.read_positive("window_radius", window_radius);
  s.read_positive("temporal_layers", temporal_layers);
  s.read_positive("temporal_heads", temporal_heads);
  s.read_positive("temporal_ff", temporal_ff);
  s.read_positive("motion_dim", motion_dim);
  s.read_positive("hidden_dim", hidden_dim);
  s.read_positive("phase_embed_dim", phase_embed_dim);
  s.read_in_range("dropout", dropout, 0.0, 1.0, false, true);
  s.read_positive("num_bins", num_bins);
  s.read_positive("base_hidden", base_hidden);
  s.read_positive("correction_hidden", correction_hidden);
  s.read("lambda", lambda);
  s.read("learn_lambda", learn_lambda);
  s.read_in_range("alpha_z", alpha_z, 0.0, 1e6);
  s.read_in_range("alpha_p", alpha_p, 0.0, 1e6);
  s.read_positive("lr", lr);
  s.read_positive("stage2_lr", stage2_lr);
  s.read_in_range("weight_decay", weight_decay, 0.0, 1e3);
  s.read_in_range("grad_clip", grad_clip, 0.0, 1e9);
  s.read("stage1_epochs", stage1_epochs);
  s.read("stage2_epochs", stage2_epochs);
  s.read_positive("patience", patience);
  s.read_positive("chunk_len", chunk_len);
  s.read_positive("chunks_per_batch", chunks_per_batch);
  s.read_positive("eval_chunk_len", eval_chunk_len);
  s.read_positive("eval_batch_frames", eval_batch_frames);
  s.read_in_range("valid_fraction", valid_fraction, 0.0, 1.0, false, true);
  s.read("seed", seed);
  s.read_positive("threads", threads);
  s.finish();
  validate();
}

void CriticConfig::validate() const {
  auto fail = [](const std::string& key, const std::string& message) { throw Error(message, {"", "", "critic." + key}); };
  if (num_bins < 2) fail("num_bins", "need at least 2 bins, got " + std::to_string(num_bins));
  if (frame_dim % temporal_heads != 0) {
    fail("temporal_heads", "frame_dim " + std::to_string(frame_dim) + " must be divisible by temporal_heads " +
                               std::to_string(temporal_heads));
  }
  if (stage1_epochs < 1) fail("stage1_epochs", "must be at least 1");
  if (stage2_epochs < 0) fail("stage2_epochs", "must be non-negative");
  if (window_radius < 1) fail("window_radius", "must be at least 1");
  if (!(cost.gamma > 0.0 && cost.gamma <= 1.0)) fail("gamma", "must be in (0, 1]");
}

std::string CriticConfig::to_json() const {
  nlohmann::json j;
  j["variant"] = variant_name(variant);
  j["gamma"] = cost.gamma;
  j["c_fail"] = cost.c_fail;
  j["obs_keys"] = obs_keys;
  j["instruction"] = instruction;
  j["frame_dim"] = frame_dim;
  j["vector_hidden"] = vector_hidden;
  j["key_embed"] = key_embed;
  j["image_channels"] = image_channels;
  j["instruction_vocab"] = instruction_vocab;
  j["instruction_dim"] = instruction_dim;
  j["max_words"] = max_words;
  j["window_radius"] = window_radius;
  j["temporal_layers"] = temporal_layers;
  j["temporal_heads"] = temporal_heads;
  j["temporal_ff"] = temporal_ff;
  j["motion_dim"] = motion_dim;
  j["hidden_dim"] = hidden_dim;
  j["phase_embed_dim"] = phase_embed_dim;
  j["dropout"] = dropout;
  j["num_bins"] = num_bins;
  j["base_hidden"] = base_hidden;
  j["correction_hidden"] = correction_hidden;
  j["lambda"] = lambda;
  j["learn_lambda"] = learn_lambda;
  j["alpha_z"] = alpha_z;
  j["alpha_p"] = alpha_p;
  j["lr"] = lr;
  j["stage2_lr"] = stage2_lr;
  j["weight_decay"] = weight_decay;
  j["grad_clip"] = grad_clip;
  j["stage1_epochs"] = stage1_epochs;
  j["stage2_epochs"] = stage2_epochs;
  j["patience"] = patience;
  j["chunk_len"] = chunk_len;
  j["chunks_per_batch"] = chunks_per_batch;
  j["eval_chunk_len"] = eval_chunk_len;
  j["eval_batch_frames"] = eval_batch_frames;
  j["valid_fraction"] = valid_fraction;
  j["seed"] = seed;
  j["threads"] = threads;
  return j.dump();
}

CriticConfig CriticConfig::from_json(const std::string& json) {
  CriticConfig c;
  try {
    auto j = nlohmann::json::parse(json);
    c.variant = parse_variant(j.at("variant").get<std::string>());
    j.at("gamma").get_to(c.cost.gamma);
    j.at("c_fail").get_to(c.cost.c_fail);
    j.at("obs_keys").get_to(c.obs_keys);
    j.at("instruction").get_to(c.instruction);
    j.at("frame_dim").get_to(c.frame_dim);
    j.at("vector_hidden").get_to(c.vector_hidden);
    j.at("key_embed").get_to(c.key_embed);
    j.at("image_channels").get_to(c.image_channels);
    j.at("instruction_vocab").get_to(c.instruction_vocab);
    j.at("instruction_dim").get_to(c.instruction_dim);
    j.at("max_words").get_to(c.max_words);
    j.at("window_radius").get_to(c.window_radius);
    j.at("temporal_layers").get_to(c.temporal_layers);
    j.at("temporal_heads").get_to(c.temporal_heads);
    j.at("temporal_ff").get_to(c.temporal_ff);
    j.at("motion_dim").get_to(c.motion_dim);
    j.at("hidden_dim").get_to(c.hidden_dim);
    j.at("phase_embed_dim").get_to(c.phase_embed_dim);
    j.at("dropout").get_to(c.dropout);
    j.at("num_bins").get_to(c.num_bins);
    j.at("base_hidden").get_to(c.base_hidden);
    j.at("correction_hidden").get_to(c.correction_hidden);
    j.at("lambda").get_to(c.lambda);
    j.at("learn_lambda").get_to(c.learn_lambda);
    j.at("alpha_z").get_to(c.alpha_z);
    j.at("alpha_p").get_to(c.alpha_p);
    j.at("lr").get_to(c.lr);
    j.at("stage2_lr").get_to(c.stage2_lr);
    j.at("weight_decay").get_to(c.weight_decay);
    j.at("grad_clip").get_to(c.grad_clip);
    j.at("stage1_epochs").get_to(c.stage1_epochs);
    j.at("stage2_epochs").get_to(c.stage2_epochs);
    j.at("patience").get_to(c.patience);
    j.at("chunk_len").get_to(c.chunk_len);
    j.at("chunks_per_batch").get_to(c.chunks_per_batch);
    j.at("eval_chunk_len").get_to(c.eval_chunk_len);
    j.at("eval_batch_frames").get_to(c.eval_batch_frames);
    j.at("valid_fraction").get_to(c.valid_fraction);
    j.at("seed").get_to(c.seed);
    j.at("threads").get_to(c.threads);
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    throw Error(std::string("invalid critic configuration JSON: ") + e.what(), {"", "", "critic"});
  }
  return c;
}

}  // namespace pace
