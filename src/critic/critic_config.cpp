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
  config_fields::TomlOverlay overlay(s);
  fields(overlay);
  s.finish();
  validate();
}

void CriticConfig::validate() const {
  auto fail = [](const std::string& key, const std::string& message) {
    throw Error(message, {"", "", "critic." + key});
  };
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

std::string CriticConfig::to_json() const { return config_fields::fields_to_json(*this).dump(); }

CriticConfig CriticConfig::from_json(const std::string& json) {
  CriticConfig c;
  try {
    nlohmann::json j = nlohmann::json::parse(json);
    // Written before the fused labelling path: LibTorch's operators, as it labelled then.
    if (j.is_object() && !j.contains("fused_kernels")) j["fused_kernels"] = false;
    config_fields::fields_from_json(c, j);
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    throw Error(std::string("invalid critic configuration JSON: ") + e.what(), {"", "", "critic"});
  }
  return c;
}

}  // namespace pace
