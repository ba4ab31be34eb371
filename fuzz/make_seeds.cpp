// Writes the seed corpora of the fuzz harnesses: a small valid episode store, labels file
// and the shipped configs' sections, each through the project's own writers.
//   make_seeds OUT_DIR        -> OUT_DIR/{store,labels,config}/...
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>

#include "core/atomic_file.h"
#include "core/error.h"
#include "data/episode_store.h"
#include "data/labels_store.h"

namespace {

pace::Episode tiny_episode(int64_t T, int64_t seed, bool images) {
  pace::Episode e;
  e.info.num_samples = T;
  e.info.task_id = seed % 2;
  e.info.task_name = "task_" + std::to_string(seed % 2);
  e.info.instruction = "put the red block in the basket";
  e.info.success = seed % 2 == 0;
  e.info.source = seed % 2 == 0 ? pace::EpisodeSource::kDemo : pace::EpisodeSource::kRollout;
  e.info.init_state = seed;
  e.info.step_limit = 20;
  e.info.num_phases = 2;
  e.actions = pace::NdArray<float>({T, pace::kActionDim});
  for (size_t i = 0; i < e.actions.values.size(); ++i) e.actions.values[i] = std::sin(0.3f * i + seed);
  e.float_obs[pace::kObsState] = pace::NdArray<float>({T, 4}, 0.5f);
  e.float_obs[pace::kObsProprio] = pace::NdArray<float>({T, 2}, 0.25f);
  if (images) e.image_obs[pace::kObsAgentviewRgb] = pace::NdArray<uint8_t>({T, 4, 4, 3}, uint8_t{7});
  for (int64_t t = 0; t < T; ++t) e.phase.push_back(static_cast<int16_t>(t < T / 2 ? 0 : 1));
  e.progress.assign(static_cast<size_t>(T), 0.5f);
  e.progress.back() = std::numeric_limits<float>::quiet_NaN();
  e.progress_external.assign(static_cast<size_t>(T), 0.25f);
  return e;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: make_seeds OUT_DIR\n");
    return 2;
  }
  namespace fs = std::filesystem;
  const fs::path out = argv[1];
  try {
    fs::create_directories(out / "store");
    fs::create_directories(out / "labels");
    {
      pace::EpisodeWriter writer = pace::EpisodeWriter::create((out / "store" / "two_demos.h5").string(), "{}");
      writer.add(tiny_episode(4, 0, false));
      writer.add(tiny_episode(3, 1, false));
      writer.set_mask("train", {"demo_0"});
      writer.set_mask("valid", {"demo_1"});
      writer.commit();
    }
    {
      pace::EpisodeWriter writer = pace::EpisodeWriter::create((out / "store" / "images.h5").string(), "{}");
      writer.add(tiny_episode(3, 2, true));
      writer.commit();
    }
    pace::LabelsFile labels;
    labels.number_attrs["gamma"] = 1.0;
    labels.string_attrs["cost_model"] = R"({"c_fail":{"0":20}})";
    labels.episodes["demo_0"].floats["cost_hat"] = {4, 3, 2, 1};
    labels.episodes["demo_0"].ints["condition"] = {1, 0, 0, 2};
    labels.episodes["demo_1"].floats["cost_hat"] = {23, 22, 21};
    labels.episodes["demo_1"].ints["condition"] = {0, 2, 2};
    pace::write_labels((out / "labels" / "labels.h5").string(), labels);
  } catch (const pace::Error& e) {
    std::fprintf(stderr, "make_seeds: %s\n", e.what());
    return 1;
  }
  return 0;
}
