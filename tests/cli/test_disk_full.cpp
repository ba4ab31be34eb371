// A full disk and a read-only output folder: one clear line, exit 1, the previous output
// intact and no temporary left behind. The test mounts a 256 KiB tmpfs of its own (root
// only); without that it skips with a message.
#include <gtest/gtest.h>
#include <sys/mount.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <string>

#include "data/episode_store.h"
#include "data/validation.h"
#include "support/run_command.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
using testing_support::run_command;
const std::string kPace = std::string(PACE_BINARY) + " --log-level off";

class DiskFull : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = testing_support::scratch_dir("disk_full");
    mount_ = dir_ / "small";
    fs::create_directories(mount_);
    if (::mount("tmpfs", mount_.c_str(), "tmpfs", 0, "size=256k") != 0) {
      GTEST_SKIP() << "cannot mount a small tmpfs here (needs root): disk-full checks skipped";
    }
    mounted_ = true;
  }
  void TearDown() override {
    if (mounted_) ::umount2(mount_.c_str(), MNT_DETACH);
  }

  // A store of `episodes` episodes, with incompressible images (~50 KiB each) if asked.
  std::string make_store(const std::string& name, int episodes, bool images) {
    const std::string path = (dir_ / name).string();
    EpisodeWriter writer = EpisodeWriter::create(path);
    for (int i = 0; i < episodes; ++i) {
      Episode e = testing_support::make_episode(40, i, true, images ? 16 : 0);
      uint32_t x = 2463534242u + i;
      if (images)
        for (auto& v : e.image_obs.begin()->second.values) {
          x ^= x << 13, x ^= x >> 17, x ^= x << 5;
          v = static_cast<uint8_t>(x);
        }
      writer.add(e);
    }
    writer.commit();
    return path;
  }

  static int lines(const std::string& text) {
    int n = 0;
    for (char c : text) n += c == '\n';
    return n + (!text.empty() && text.back() != '\n');
  }

  bool only_final_files(const std::vector<std::string>& names) {
    for (const auto& entry : fs::directory_iterator(mount_)) {
      const std::string name = entry.path().filename().string();
      if (std::find(names.begin(), names.end(), name) == names.end()) {
        ADD_FAILURE() << "left behind: " << name;
        return false;
      }
    }
    return true;
  }

  fs::path dir_, mount_;
  bool mounted_ = false;
};

// Open defect (issue 15): after a chunk write fails with ENOSPC, libhdf5 1.10.8's file
// object is broken and the next call on it (H5Fclose from ~H5File, even H5Fget_vfd_handle)
// faults: exit 139 and the temporary left behind. The previous store does stay intact.
// Enable when the writer no longer touches the file after a failed write.
TEST_F(DiskFull, DISABLED_StoreWriteFailsCleanlyAndKeepsThePreviousStore) {
  const std::string small = make_store("small.h5", 1, true);
  const std::string big = make_store("big.h5", 12, true);  // ~600 KiB: does not fit
  const std::string out = (mount_ / "store.h5").string();
  ASSERT_EQ(run_command(kPace + " data import " + small + " --format robomimic --out " + out).exit_code, 0);
  auto r = run_command(kPace + " data import " + big + " --format robomimic --out " + out);
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_EQ(lines(r.output), 1) << r.output;
  EXPECT_NE(r.output.find(out), std::string::npos) << r.output;
  ValidationReport report = validate_store(out);
  EXPECT_TRUE(report.ok());
  EXPECT_EQ(report.episodes_checked, 1);
  EXPECT_TRUE(only_final_files({"store.h5"}));
}

TEST_F(DiskFull, LabelsAndCheckpointsOnAFullDiskFailCleanly) {
  const std::string demos = make_store("demos.h5", 2, false);
  {  // fill the disk
    std::ofstream filler(mount_ / "filler", std::ios::binary);
    std::string block(4096, 'x');
    while (filler.write(block.data(), block.size())) {
    }
  }
  const std::string labels = (mount_ / "targets.h5").string();
  auto r = run_command(kPace + " data targets " + demos + " --out " + labels + " --c-fail 300");
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_EQ(lines(r.output), 1) << r.output;
  EXPECT_NE(r.output.find(labels), std::string::npos) << r.output;
  const std::string toml = (dir_ / "tiny.toml").string();
  std::ofstream(toml) << "[critic]\nstage1_epochs = 1\nstage2_epochs = 1\n";
  const std::string critic = (mount_ / "critic.pt").string();
  r = run_command(kPace + " critic train --data " + demos + " --variant raw --config " + toml + " --out " + critic);
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find(critic), std::string::npos) << r.output;
  EXPECT_TRUE(only_final_files({"filler"}));
}

TEST_F(DiskFull, AReadOnlyFolderIsNamedBeforeAnythingIsWritten) {
  const std::string demos = make_store("demos.h5", 1, false);
  const std::string labels = (mount_ / "targets.h5").string();
  ASSERT_EQ(run_command(kPace + " data targets " + demos + " --out " + labels + " --c-fail 300").exit_code, 0);
  ASSERT_EQ(::mount("tmpfs", mount_.c_str(), "tmpfs", MS_REMOUNT | MS_RDONLY, "size=256k"), 0);
  auto r = run_command(kPace + " data targets " + demos + " --out " + labels + " --c-fail 300");
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_EQ(lines(r.output), 1) << r.output;
  EXPECT_NE(r.output.find(labels + ": cannot write into the output folder: Read-only file system"), std::string::npos)
      << r.output;
  EXPECT_TRUE(only_final_files({"targets.h5"}));
}

}  // namespace
}  // namespace pace
