#include "cli/encoder_flag.h"

namespace pace::cli {

void add_encoder_flag(CLI::App* cmd, std::string& path) {
  cmd->add_option("--encoder", path,
                  "frozen visual encoder (`pace encoder train`, a loop's RUN/shared/pretrain/visual_encoder.pt)\n"
                  "for a policy that reads obs/features: its camera is rendered at its size and encoded each replan");
}

std::shared_ptr<const nn::VisualFeatureEncoder> encoder_from_flag(const std::string& path) {
  if (path.empty()) return nullptr;
  return std::make_shared<const nn::VisualFeatureEncoder>(nn::VisualFeatureEncoder::load(path));
}

}  // namespace pace::cli
