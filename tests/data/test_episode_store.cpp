#include "data/episode_store.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>

#include "core/error.h"
#include "data/hdf5_io.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
using testing_support::make_episode;

const fs::path dir = testing_support::scratch_dir("store");

void expect_same_floats(const std::vector<float>& a, const std::vector<float>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    if (std::isnan(a[i])) {
      EXPECT_TRUE(std::isnan(b[i])) << i;
    } else {
      EXPECT_EQ(a[i], b[i]) << i;
    }
  }
}

TEST(EpisodeStore, RoundTripsEveryField) {
  Episode original = make_episode(37, 3, false, 16);
  original.float_obs[kObsFeatures] = NdArray<float>({37, 8}, 0.125f);
  original.image_obs[kObsEyeInHandRgb] = original.image_obs[kObsAgentviewRgb];
  original.info.source = EpisodeSource::kCorrection;
  const std::string path = (dir / "round_trip.h5").string();
  {
    EpisodeWriter writer = EpisodeWriter::create(path, R"({"env_name":"pace"})");
    EXPECT_EQ(writer.add(original), "demo_0");
    writer.set_mask("valid", {"demo_0"});
    writer.commit();
  }
  EpisodeReader reader(path);
  ASSERT_EQ(reader.episodes().size(), 1u);
  EXPECT_EQ(reader.dataset_info().env_args, R"({"env_name":"pace"})");
  EXPECT_EQ(reader.dataset_info().masks.at("valid"), std::vector<std::string>{"demo_0"});
  Episode back = reader.read("demo_0");
  const EpisodeInfo& a = original.info;
  const EpisodeInfo& b = back.info;
  EXPECT_EQ(b.name, "demo_0");
  EXPECT_EQ(b.num_samples, a.num_samples);
  EXPECT_EQ(b.task_id, a.task_id);
  EXPECT_EQ(b.task_name, a.task_name);
  EXPECT_EQ(b.instruction, a.instruction);
  EXPECT_EQ(b.success, a.success);
  EXPECT_EQ(b.source, a.source);
  EXPECT_EQ(b.round, a.round);
  EXPECT_EQ(b.seed, a.seed);
  EXPECT_EQ(b.init_state, a.init_state);
  EXPECT_EQ(b.step_limit, a.step_limit);
  EXPECT_EQ(b.num_phases, a.num_phases);
  EXPECT_EQ(back.actions.shape, original.actions.shape);
  expect_same_floats(back.actions.values, original.actions.values);
  ASSERT_EQ(back.float_obs.size(), 3u);
  for (const auto& [key, array] : original.float_obs) {
    EXPECT_EQ(back.float_obs.at(key).shape, array.shape) << key;
    expect_same_floats(back.float_obs.at(key).values, array.values);
  }
  for (const auto& [key, array] : original.image_obs) {
    EXPECT_EQ(back.image_obs.at(key).shape, array.shape) << key;
    EXPECT_EQ(back.image_obs.at(key).values, array.values) << key;
  }
  EXPECT_EQ(back.phase, original.phase);
  expect_same_floats(back.progress, original.progress);
  expect_same_floats(back.progress_external, original.progress_external);
}

TEST(EpisodeStore, MetadataAndShapesWithoutReadingFrames) {
  const std::string path = (dir / "meta.h5").string();
  {
    EpisodeWriter writer = EpisodeWriter::create(path);
    writer.add(make_episode(10, 1, true, 8));
    writer.add(make_episode(12, 2, false));
    writer.commit();
  }
  EpisodeReader reader(path);
  ASSERT_EQ(reader.episodes().size(), 2u);
  EXPECT_EQ(reader.episodes()[1].num_samples, 12);
  auto keys = reader.obs_keys("demo_0");
  ASSERT_EQ(keys.size(), 3u);
  EXPECT_EQ(keys[0].key, "agentview_rgb");
  EXPECT_TRUE(keys[0].is_image);
  EXPECT_EQ(keys[0].shape, (std::vector<int64_t>{8, 8, 3}));
  ReadOptions no_images;
  no_images.images = false;
  Episode e = reader.read("demo_0", no_images);
  EXPECT_TRUE(e.image_obs.empty());
  EXPECT_EQ(e.float_obs.size(), 2u);
}

TEST(EpisodeStore, ImagesAreChunkedAndCompressed) {
  const std::string path = (dir / "images.h5").string();
  {
    EpisodeWriter writer = EpisodeWriter::create(path);
    writer.add(make_episode(20, 1, true, 32));
    writer.commit();
  }
  H5::H5File file(path, H5F_ACC_RDONLY);
  H5::DataSet images = file.openDataSet("data/demo_0/obs/agentview_rgb");
  H5::DSetCreatPropList plist = images.getCreatePlist();
  EXPECT_EQ(plist.getLayout(), H5D_CHUNKED);
  EXPECT_GT(plist.getNfilters(), 0);
}

TEST(EpisodeStore, RobomimicConventionsAreWritten) {
  const std::string path = (dir / "robomimic.h5").string();
  {
    EpisodeWriter writer = EpisodeWriter::create(path);
    writer.add(make_episode(5, 1, true));
    writer.add(make_episode(6, 2, false));
    writer.commit();
  }
  H5::H5File file(path, H5F_ACC_RDONLY);
  H5::Group data = file.openGroup("data");
  EXPECT_EQ(hdf5::read_int_attr(data, "total").value(), 11);
  H5::Group demo = file.openGroup("data/demo_0");
  std::vector<uint8_t> dones(5);
  demo.openDataSet("dones").read(dones.data(), H5::PredType::NATIVE_UINT8);
  EXPECT_EQ(dones, (std::vector<uint8_t>{0, 0, 0, 0, 1}));
  std::vector<float> rewards = hdf5::read_float_vector(file.openGroup("data/demo_1"), "rewards");
  EXPECT_EQ(rewards.back(), 0.0f);  // failure: no success reward
}

TEST(EpisodeStore, AppendKeepsExistingEpisodesAndNumbersOn) {
  const std::string path = (dir / "append.h5").string();
  {
    EpisodeWriter writer = EpisodeWriter::create(path);
    writer.add(make_episode(5, 1, true));
    writer.commit();
  }
  {
    EpisodeWriter writer = EpisodeWriter::append(path);
    EXPECT_EQ(writer.add(make_episode(7, 2, false)), "demo_1");
    writer.commit();
  }
  EpisodeReader reader(path);
  ASSERT_EQ(reader.episodes().size(), 2u);
  EXPECT_EQ(reader.episodes()[0].num_samples, 5);
  EXPECT_EQ(reader.episodes()[1].num_samples, 7);
  H5::H5File file(path, H5F_ACC_RDONLY);
  EXPECT_EQ(hdf5::read_int_attr(file.openGroup("data"), "total").value(), 12);
}

TEST(EpisodeStore, FailedAppendLosesNothing) {
  const std::string path = (dir / "append_fail.h5").string();
  {
    EpisodeWriter writer = EpisodeWriter::create(path);
    writer.add(make_episode(5, 1, true));
    writer.commit();
  }
  const auto size_before = fs::file_size(path);
  Episode bad = make_episode(6, 2, false);
  bad.actions.values[3] = std::nanf("");
  try {
    EpisodeWriter writer = EpisodeWriter::append(path);
    writer.add(make_episode(4, 3, true));  // a good one first: must not land either
    writer.add(bad);
    writer.commit();
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), path + ":demo_2:actions: NaN at frame 0");
  }
  EXPECT_EQ(fs::file_size(path), size_before);
  EpisodeReader reader(path);
  EXPECT_EQ(reader.episodes().size(), 1u);
  for (const auto& entry : fs::directory_iterator(dir)) {
    EXPECT_EQ(entry.path().string().find("append_fail.h5.tmp"), std::string::npos) << entry.path();
  }
}

TEST(EpisodeStore, CreateLeavesNoFileOnFailure) {
  const std::string path = (dir / "never.h5").string();
  Episode empty = make_episode(3, 1, true);
  empty.info.num_samples = 0;
  {
    EpisodeWriter writer = EpisodeWriter::create(path);
    EXPECT_THROW(writer.add(empty), Error);
  }
  EXPECT_FALSE(fs::exists(path));
}

TEST(EpisodeStore, BadFilesAreClearErrors) {
  const std::string missing = (dir / "missing.h5").string();
  try {
    EpisodeReader reader(missing);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), missing + ": no such file");
  }
  const std::string text = (dir / "not_hdf5.h5").string();
  {
    std::FILE* f = std::fopen(text.c_str(), "w");
    std::fputs("hello, not hdf5", f);
    std::fclose(f);
  }
  try {
    EpisodeReader reader(text);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), text + ": not an HDF5 file");
  }
  // A store cut short halfway through.
  const std::string good = (dir / "to_truncate.h5").string();
  {
    EpisodeWriter writer = EpisodeWriter::create(good);
    writer.add(make_episode(200, 1, true, 16));
    writer.commit();
  }
  const std::string truncated = (dir / "truncated.h5").string();
  fs::copy_file(good, truncated, fs::copy_options::overwrite_existing);
  fs::resize_file(truncated, fs::file_size(good) / 2);
  try {
    EpisodeReader reader(truncated);
    reader.read("demo_0");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind(truncated + ":", 0), 0u) << e.what();
  }
}

TEST(EpisodeStore, MissingKeyAndUnknownEpisodeAreNamed) {
  const std::string path = (dir / "missing_key.h5").string();
  {
    EpisodeWriter writer = EpisodeWriter::create(path);
    writer.add(make_episode(5, 1, true));
    writer.commit();
  }
  {
    H5::H5File file(path, H5F_ACC_RDWR);
    file.unlink("data/demo_0/actions");
  }
  EpisodeReader reader(path);
  try {
    reader.read("demo_0");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), path + ":data/demo_0:actions: missing dataset");
  }
  try {
    reader.read("demo_9");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), path + ":demo_9: no such episode");
  }
}

TEST(EpisodeStore, WrongShapeIsNamed) {
  Episode e = make_episode(5, 1, true);
  e.actions = NdArray<float>({5, 6});
  try {
    check_episode(e, "f.h5");
    FAIL();
  } catch (const Error& error) {
    EXPECT_STREQ(error.what(), "f.h5:actions: expected shape [T,7], got [5,6]");
  }
  Episode short_obs = make_episode(5, 1, true);
  short_obs.info.name = "demo_4";
  short_obs.float_obs[kObsState] = NdArray<float>({4, 5});
  try {
    check_episode(short_obs, "f.h5");
    FAIL();
  } catch (const Error& error) {
    EXPECT_STREQ(error.what(), "f.h5:demo_4:obs/state: has 4 frames, expected num_samples = 5 (shape [4,5])");
  }
  Episode inf = make_episode(5, 1, true);
  inf.float_obs[kObsProprio].at(2, 1) = INFINITY;
  EXPECT_THROW(check_episode(inf, "f.h5"), Error);
  Episode bad_progress = make_episode(5, 1, true);
  bad_progress.progress[1] = 1.5f;
  EXPECT_THROW(check_episode(bad_progress, "f.h5"), Error);
}

TEST(EpisodeStore, H5pyReadsOurFilesLikeRobomimic) {
  // Independent check with h5py (Debian's python3-h5py): robomimic's own access patterns.
  if (std::system("/usr/bin/python3 -c 'import h5py' 2>/dev/null") != 0) GTEST_SKIP() << "python3-h5py missing";
  const std::string path = (dir / "h5py.h5").string();
  {
    EpisodeWriter writer = EpisodeWriter::create(path, R"({"env_name":"pace"})");
    writer.add(make_episode(9, 1, true));
    writer.add(make_episode(4, 2, false));
    writer.set_mask("train", {"demo_0"});
    writer.set_mask("valid", {"demo_1"});
    writer.commit();
  }
  const std::string script = (dir / "check.py").string();
  {
    std::FILE* f = std::fopen(script.c_str(), "w");
    std::fputs(
        "import h5py, json, sys\n"
        "f = h5py.File(sys.argv[1], 'r')\n"
        "demos = sorted(f['data'].keys(), key=lambda k: int(k[5:]))\n"
        "assert demos == ['demo_0', 'demo_1'], demos\n"
        "assert f['data'].attrs['total'] == 13\n"
        "assert json.loads(f['data'].attrs['env_args'])['env_name'] == 'pace'\n"
        "assert f['data/demo_0'].attrs['num_samples'] == 9\n"
        "assert f['data/demo_0/actions'].shape == (9, 7)\n"
        "assert f['data/demo_0/obs/state'].shape == (9, 5)\n"
        "assert [m.decode() for m in f['mask/train'][:]] == ['demo_0']\n"
        "assert [m.decode() for m in f['mask/valid'][:]] == ['demo_1']\n"
        "assert f['data/demo_1'].attrs['source'] == 'rollout'\n"
        "assert int(f['data/demo_1/dones'][-1]) == 1\n",
        f);
    std::fclose(f);
  }
  EXPECT_EQ(std::system(("/usr/bin/python3 " + script + " " + path).c_str()), 0);
}

}  // namespace
}  // namespace pace
