#include "data/validation.h"

#include <gtest/gtest.h>

#include "data/episode_store.h"
#include "data/hdf5_io.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

const auto dir = testing_support::scratch_dir("validation");

std::string write_store(const std::string& name, int episodes) {
  const std::string path = (dir / name).string();
  EpisodeWriter writer = EpisodeWriter::create(path);
  for (int i = 0; i < episodes; ++i) writer.add(testing_support::make_episode(8 + i, i, i % 2 == 0));
  writer.set_mask("train", {"demo_0"});
  writer.set_mask("valid", {"demo_1"});
  writer.commit();
  return path;
}

TEST(Validation, SoundStorePasses) {
  ValidationReport report = validate_store(write_store("sound.h5", 3));
  EXPECT_TRUE(report.ok()) << report.problems.front();
  EXPECT_EQ(report.episodes_checked, 3);
  EXPECT_EQ(report.frames_checked, 8 + 9 + 10);
}

TEST(Validation, ReportsEveryProblemWithItsPlace) {
  const std::string path = write_store("broken.h5", 3);
  {
    H5::H5File file(path, H5F_ACC_RDWR);
    H5::Group demo0 = file.openGroup("data/demo_0");
    hdf5::write_int_attr(demo0, "num_samples", 99);  // length mismatch
    H5::Group demo2 = file.openGroup("data/demo_2");
    std::vector<int16_t> phase(10, 7);  // beyond num_phases = 3
    demo2.unlink("phase");
    hdf5::write_i16_vector(demo2, "phase", phase);
    H5::Group mask = file.openGroup("mask");
    hdf5::write_string_list(mask, "valid", {"demo_1", "demo_7", "demo_0"});
  }
  ValidationReport report = validate_store(path);
  ASSERT_FALSE(report.ok());
  auto has = [&](const std::string& text) {
    for (const auto& p : report.problems)
      if (p.find(text) != std::string::npos) return true;
    return false;
  };
  EXPECT_TRUE(has(path + ":demo_0:actions: has 8 frames, expected num_samples = 99")) << report.problems[0];
  EXPECT_TRUE(has(path + ":demo_2:phase: phase 7 out of range at frame 0"));
  EXPECT_TRUE(has(path + ":mask/valid: lists 'demo_7', which is not in data/"));
  EXPECT_TRUE(has("'demo_0' is in both mask/train and mask/valid"));
}

TEST(Validation, NonHdf5IsOneProblem) {
  const std::string path = (dir / "text.h5").string();
  std::FILE* f = std::fopen(path.c_str(), "w");
  std::fputs("no", f);
  std::fclose(f);
  ValidationReport report = validate_store(path);
  ASSERT_EQ(report.problems.size(), 1u);
  EXPECT_EQ(report.problems[0], path + ": not an HDF5 file");
}

}  // namespace
}  // namespace pace
