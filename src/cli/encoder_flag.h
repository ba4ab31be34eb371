#pragma once
// --encoder, which `pace policy eval` and `pace sim collect --policy` share: the frozen visual
// encoder whose obs/features a policy reads, computed on the fly from the environments' camera.
#include <CLI/CLI.hpp>
#include <memory>
#include <string>

#include "nn/visual_features.h"

namespace pace::cli {

void add_encoder_flag(CLI::App* cmd, std::string& path);
// The encoder at `path` (pace::Error naming the file), or null for an empty path.
std::shared_ptr<const nn::VisualFeatureEncoder> encoder_from_flag(const std::string& path);

}  // namespace pace::cli
