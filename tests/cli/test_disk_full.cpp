// A full disk and a read-only output folder: one clear line, exit 1, the previous output
// intact and no temporary left behind. The test mounts a 256 KiB tmpfs of its own (root
// only); without that it skips with a message.
#include <gtest/gtest.h>
#include <sys/mount.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <string>

#include "core/atomic_file.h"
#include "core/error.h"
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

// A store that runs out of space part-way: libhdf5's own driver left the library unable to
// close the file (exit 139, the temporary left behind); ours records the failure and lets
// the file close (src/data/hdf5_write_driver.h).
TEST_F(DiskFull, StoreWriteFailsCleanlyAndKeepsThePreviousStore) {
  const std::string small = make_store("small.h5", 1, true);
  const std::string big = make_store("big.h5", 12, true);  // ~600 KiB: does not fit
  const std::string out = (mount_ / "store.h5").string();
  ASSERT_EQ(run_command(kPace + " data import " + small + " --format robomimic --out " + out).exit_code, 0);
  auto r = run_command(kPace + " data import " + big + " --format robomimic --out " + out);
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_EQ(lines(r.output), 1) << r.output;
  EXPECT_NE(r.output.find(out + ": no space left on device: the store was not written"), std::string::npos)
      << r.output;
  ValidationReport report = validate_store(out);
  EXPECT_TRUE(report.ok());
  EXPECT_EQ(report.episodes_checked, 1);
  EXPECT_TRUE(only_final_files({"store.h5"}));
}

// The same in this process, through the library: the failure is a pace::Error naming the
// store, the temporary is gone, and the library still works: the next store written here
// (once there is room) is whole. Before the driver the first writer's destructor faulted.
TEST_F(DiskFull, AFailedStoreWriteLeavesTheLibraryUsable) {
  const std::string out = (mount_ / "store.h5").string();
  uint32_t x = 88172645u;
  auto noisy_episode = [&x](int seed) {
    Episode e = testing_support::make_episode(40, seed, true, 16);
    for (auto& v : e.image_obs.begin()->second.values) {
      x ^= x << 13, x ^= x >> 17, x ^= x << 5;
      v = static_cast<uint8_t>(x);
    }
    return e;
  };
  int added = 0;
  try {
    EpisodeWriter writer = EpisodeWriter::create(out);
    for (; added < 12; ++added) writer.add(noisy_episode(added));
    writer.commit();
    ADD_FAILURE() << "12 episodes of ~50 KiB fitted into 256 KiB";
  } catch (const Error& e) {
    EXPECT_EQ(e.context().file, out);
    EXPECT_NE(std::string(e.what()).find("no space left on device"), std::string::npos) << e.what();
  }
  EXPECT_GT(added, 0) << "the first episode should have fitted";
  EXPECT_FALSE(fs::exists(out));
  EXPECT_TRUE(only_final_files({}));
  // Appending to a store on a disk with room for the copy but not for the new episodes: the
  // store stays as it was.
  const Episode kept = noisy_episode(100);
  {
    EpisodeWriter writer = EpisodeWriter::create(out);
    writer.add(kept);
    writer.commit();
  }
  EXPECT_THROW(
      {
        EpisodeWriter writer = EpisodeWriter::append(out);
        for (int i = 0; i < 12; ++i) writer.add(noisy_episode(200 + i));
        writer.commit();
      },
      Error);
  ValidationReport report = validate_store(out);
  EXPECT_TRUE(report.ok()) << (report.problems.empty() ? "" : report.problems.front());
  EXPECT_EQ(report.episodes_checked, 1);
  EXPECT_EQ(EpisodeReader(out).read("demo_0").image_obs.begin()->second.values,
            kept.image_obs.begin()->second.values);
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
  EXPECT_NE(r.output.find(labels + ": no space left on device"), std::string::npos) << r.output;
  const std::string toml = (dir_ / "tiny.toml").string();
  std::ofstream(toml) << "[critic]\nstage1_epochs = 1\nstage2_epochs = 1\n";
  const std::string critic = (mount_ / "critic.pt").string();
  r = run_command(kPace + " critic train --data " + demos + " --variant raw --config " + toml + " --out " + critic);
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find(critic + ": no space left on device: the checkpoint was not written"), std::string::npos)
      << r.output;
  // Text outputs (run summaries, configs) go through the same write.
  const std::string notes = (mount_ / "notes.txt").string();
  try {
    write_text_file_atomically(notes, std::string(64 * 1024, 'n'));
    ADD_FAILURE() << "64 KiB fitted on a full disk";
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), (notes + ": no space left on device: the file was not written (a previous file under "
                                     "this name is unchanged)").c_str());
  }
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
