// `pace encoder train` and `pace data features`: the frozen visual feature encoder
// (nn/visual_features.h) and the `obs/features` it adds to a store. Parsing and printing only.
#include <cstdio>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "cli/commands.h"
#include "core/config.h"
#include "core/error.h"
#include "core/progress.h"
#include "data/episode_store.h"
#include "nn/visual_features.h"

namespace pace::cli {

namespace {

void add_encoder_train(CLI::App& encoder) {
  auto* cmd = encoder.add_subcommand(
      "train",
      "Train the frozen visual feature encoder (a small convolutional autoencoder, pixel reconstruction) on\n"
      "the camera frames of one or more stores; `pace data features` then adds its bottleneck to any store\n"
      "as obs/features for the critic. Settings: the [features] table of --config (image_key, feature_dim,\n"
      "channels, steps, batch_size, lr, frame_stride, seed, threads).\n"
      "Example: pace encoder train --data corpus.h5 --steps 1500 --out encoder.pt");
  struct Args {
    std::vector<std::string> data;
    std::string out, config_path, image_key;
    int steps = 0;
    int64_t seed = -1;
    bool json = false;
  };
  auto a = std::make_shared<Args>();
  cmd->add_option("--data", a->data, "episode store(s) with camera frames, comma-separated")->required()->delimiter(',');
  cmd->add_option("--out", a->out, "encoder checkpoint (.pt), written atomically")->required();
  cmd->add_option("--config", a->config_path, "TOML file whose [features] table overrides the defaults");
  cmd->add_option("--image-key", a->image_key, "camera observation to encode (default agentview_rgb)");
  cmd->add_option("--steps", a->steps, "optimiser steps (default: the config's)");
  cmd->add_option("--seed", a->seed, "seed (default: the config's)");
  cmd->add_flag("--json", a->json, "print the training summary as JSON");
  cmd->callback([a] {
    nn::VisualFeatureConfig config;
    if (!a->config_path.empty()) {
      ConfigDocument doc = ConfigDocument::from_file(a->config_path);
      ConfigSection section = doc.section("features");
      config.overlay(section);
      section.finish();
    }
    if (!a->image_key.empty()) config.image_key = a->image_key;
    if (a->steps < 0) throw Error("must be positive", {"", "", "--steps"});
    if (a->steps > 0) config.steps = a->steps;
    if (a->seed >= 0) config.seed = a->seed;
    nn::VisualFeatureTrainSummary s;
    nn::VisualFeatureEncoder encoder =
        nn::VisualFeatureEncoder::train(a->data, config, /*progress=*/!a->json, &s);
    encoder.save(a->out);
    if (a->json) {
      nlohmann::json j = {{"out", a->out},
                          {"frames", s.frames},
                          {"image_size", s.image_size},
                          {"feature_dim", config.feature_dim},
                          {"first_loss", s.first_loss},
                          {"final_loss", s.final_loss},
                          {"held_out_loss", s.held_out_loss},
                          {"seconds", s.seconds}};
      std::cout << j.dump() << "\n";
    } else {
      std::printf(
          "%s: %d-wide features of %s at %lldx%lld, %lld frames, reconstruction MSE %.5f -> %.5f "
          "(held-out %.5f), %.1f s\n",
          a->out.c_str(), config.feature_dim, config.image_key.c_str(), static_cast<long long>(s.image_size),
          static_cast<long long>(s.image_size), static_cast<long long>(s.frames), s.first_loss, s.final_loss,
          s.held_out_loss, s.seconds);
    }
  });
}

void add_data_features(CLI::App& data) {
  auto* cmd = data.add_subcommand(
      "features",
      "Add obs/features [T, D] to every episode of a store: the frozen visual encoder's features of its camera\n"
      "(`pace encoder train`). Works on any store with that camera, a LIBERO import included.\n"
      "Example: pace data features --encoder encoder.pt --data rollouts.h5 --out rollouts_f.h5");
  struct Args {
    std::string encoder, data, out;
    bool drop_images = false;
  };
  auto a = std::make_shared<Args>();
  cmd->add_option("--encoder", a->encoder, "visual encoder checkpoint (.pt)")->required();
  cmd->add_option("--data", a->data, "input episode store (.h5)")->required();
  cmd->add_option("--out", a->out, "output store (.h5), written atomically; may be the input")->required();
  cmd->add_flag("--drop-images", a->drop_images, "leave the camera frames out of the output");
  cmd->callback([a] {
    nn::VisualFeatureEncoder encoder = nn::VisualFeatureEncoder::load(a->encoder);
    const int64_t episodes = static_cast<int64_t>(EpisodeReader(a->data).episodes().size());
    ProgressBar bar("features", episodes);
    nn::FeatureStoreSummary s = nn::add_visual_features(encoder, a->data, a->out, !a->drop_images, &bar);
    bar.finish();
    std::printf("%s: obs/features [%d] from obs/%s for %lld episodes, %lld frames\n", a->out.c_str(),
                encoder.config().feature_dim, encoder.config().image_key.c_str(), static_cast<long long>(s.episodes),
                static_cast<long long>(s.frames));
  });
}

}  // namespace

void add_features_commands(CLI::App& app) {
  add_data_features(*app.get_subcommand("data"));
  auto* encoder = app.add_subcommand("encoder", "Frozen visual feature encoder for the critic");
  add_encoder_train(*encoder);
  encoder->require_subcommand(1);
}

}  // namespace pace::cli
