#include "data/import.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "data/episode_store.h"
#include "data/hdf5_io.h"
#include "data/validation.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
const fs::path dir = testing_support::scratch_dir("import");

void write_double_matrix(H5::Group& g, const std::string& name, int64_t rows, int64_t cols, double base) {
  std::vector<double> values(static_cast<size_t>(rows * cols));
  for (size_t i = 0; i < values.size(); ++i) values[i] = base + 0.001 * static_cast<double>(i);
  hsize_t dims[2] = {static_cast<hsize_t>(rows), static_cast<hsize_t>(cols)};
  H5::DataSet ds = g.createDataSet(name, H5::PredType::NATIVE_DOUBLE, H5::DataSpace(2, dims));
  ds.write(values.data(), H5::PredType::NATIVE_DOUBLE);
}

void write_images(H5::Group& g, const std::string& name, int64_t rows, int64_t size) {
  std::vector<uint8_t> values(static_cast<size_t>(rows * size * size * 3));
  for (size_t i = 0; i < values.size(); ++i) values[i] = static_cast<uint8_t>(i % 256);
  hsize_t dims[4] = {static_cast<hsize_t>(rows), static_cast<hsize_t>(size), static_cast<hsize_t>(size), 3};
  H5::DataSet ds = g.createDataSet(name, H5::PredType::NATIVE_UINT8, H5::DataSpace(4, dims));
  ds.write(values.data(), H5::PredType::NATIVE_UINT8);
}

// A file in the layout of LIBERO's scripts/create_dataset.py.
std::string write_libero_file(const std::string& name, const std::string& instruction, int demos,
                              bool drop_ee_states = false) {
  const std::string path = (dir / name).string();
  H5::H5File file(path, H5F_ACC_TRUNC);
  H5::Group data = file.createGroup("data");
  hdf5::write_string_attr(data, "problem_info", nlohmann::json{{"language_instruction", instruction}}.dump());
  hdf5::write_string_attr(data, "env_args", R"({"env_name": "Libero_Kitchen_Tabletop_Manipulation"})");
  hdf5::write_string_attr(data, "bddl_file_name", "libero/bddl_files/libero_10/" + name.substr(0, name.size() - 5) + ".bddl");
  hdf5::write_int_attr(data, "num_demos", demos);
  for (int d = 0; d < demos; ++d) {
    const int64_t T = 20 + d;
    H5::Group demo = data.createGroup("demo_" + std::to_string(d));
    hdf5::write_int_attr(demo, "num_samples", T);
    H5::Group obs = demo.createGroup("obs");
    write_images(obs, "agentview_rgb", T, 8);
    write_images(obs, "eye_in_hand_rgb", T, 8);
    write_double_matrix(obs, "gripper_states", T, 2, 0.5);
    write_double_matrix(obs, "joint_states", T, 7, 1.0);
    if (!drop_ee_states) write_double_matrix(obs, "ee_states", T, 6, 2.0);
    write_double_matrix(demo, "actions", T, 7, -0.5);
    write_double_matrix(demo, "states", T, 40, 0.0);
    std::vector<uint8_t> dones(static_cast<size_t>(T), 0), rewards(static_cast<size_t>(T), 0);
    dones.back() = 1;
    rewards.back() = 1;
    hdf5::write_u8_vector(demo, "dones", dones);
    hdf5::write_u8_vector(demo, "rewards", rewards);
  }
  return path;
}

TEST(Import, LiberoFilesBecomeOneStoreOfSuccessfulDemos) {
  auto a = write_libero_file("KITCHEN_SCENE3_turn_on_the_stove_demo.hdf5", "turn on the stove and put the moka pot on it", 2);
  auto b = write_libero_file("LIVING_ROOM_SCENE2_put_both_demo.hdf5", "put both the alphabet soup and the tomato sauce in the basket", 3);
  const std::string out = (dir / "libero.h5").string();
  ImportOptions options;
  options.format = ImportFormat::kLibero;
  options.step_limit = 520;
  ImportResult result = import_files({a, b}, out, options);
  EXPECT_EQ(result.episodes, 5);
  EXPECT_EQ(result.tasks, 2);
  EXPECT_EQ(result.frames, 20 + 21 + 20 + 21 + 22);
  EXPECT_TRUE(validate_store(out).ok());

  EpisodeReader reader(out);
  ASSERT_EQ(reader.episodes().size(), 5u);
  const EpisodeInfo& first = reader.episodes()[0];
  EXPECT_EQ(first.task_id, 0);
  EXPECT_EQ(first.task_name, "KITCHEN_SCENE3_turn_on_the_stove_demo");
  EXPECT_EQ(first.instruction, "turn on the stove and put the moka pot on it");
  EXPECT_TRUE(first.success);
  EXPECT_EQ(first.source, EpisodeSource::kDemo);
  EXPECT_EQ(first.step_limit, 520);
  EXPECT_EQ(reader.episodes()[4].task_id, 1);
  EXPECT_EQ(reader.episodes()[4].instruction, "put both the alphabet soup and the tomato sauce in the basket");

  Episode e = reader.read("demo_1");
  EXPECT_EQ(e.length(), 21);
  EXPECT_EQ(e.float_obs.at(kObsProprio).shape, (std::vector<int64_t>{21, 8}));
  EXPECT_EQ(e.float_obs.at(kObsState).shape, (std::vector<int64_t>{21, 15}));
  // proprio = [ee_states, gripper_states]: first row's 7th value is gripper_states[0][0].
  EXPECT_FLOAT_EQ(e.float_obs.at(kObsProprio).at(0, 0), 2.0f);
  EXPECT_FLOAT_EQ(e.float_obs.at(kObsProprio).at(0, 6), 0.5f);
  EXPECT_FLOAT_EQ(e.float_obs.at(kObsState).at(0, 8), 1.0f);
  EXPECT_EQ(e.image_obs.at(kObsAgentviewRgb).shape, (std::vector<int64_t>{21, 8, 8, 3}));
  EXPECT_EQ(e.image_obs.at(kObsEyeInHandRgb).values[5], 5);
  EXPECT_FLOAT_EQ(e.actions.at(0, 1), -0.499f);
  EXPECT_EQ(e.phase, std::vector<int16_t>(21, -1));
  EXPECT_TRUE(std::isnan(e.progress[0]));
  EXPECT_EQ(e.float_obs.count("states"), 0u);  // simulator state is not an observation
  auto env_args = nlohmann::json::parse(reader.dataset_info().env_args);
  EXPECT_TRUE(env_args.contains("KITCHEN_SCENE3_turn_on_the_stove_demo"));
}

TEST(Import, MissingLiberoKeyIsNamedAndNoOutputIsLeft) {
  auto bad = write_libero_file("BROKEN_demo.hdf5", "x", 1, /*drop_ee_states=*/true);
  const std::string out = (dir / "broken_out.h5").string();
  try {
    import_files({bad}, out, ImportOptions{});
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), bad + ":demo_0:obs/ee_states: missing dataset");
  }
  EXPECT_FALSE(fs::exists(out));
}

TEST(Import, RobomimicFileWithMasks) {
  const std::string path = (dir / "lift_low_dim.hdf5").string();
  {
    H5::H5File file(path, H5F_ACC_TRUNC);
    H5::Group data = file.createGroup("data");
    hdf5::write_string_attr(data, "env_args", R"({"env_name": "Lift", "type": 1})");
    for (int d = 0; d < 3; ++d) {
      H5::Group demo = data.createGroup("demo_" + std::to_string(d + 1));  // robomimic counts from 1 too
      hdf5::write_int_attr(demo, "num_samples", 10);
      H5::Group obs = demo.createGroup("obs");
      write_double_matrix(obs, "object", 10, 10, 0.0);
      write_double_matrix(obs, "robot0_eef_pos", 10, 3, 1.0);
      write_double_matrix(obs, "robot0_eef_quat", 10, 4, 2.0);
      write_double_matrix(obs, "robot0_gripper_qpos", 10, 2, 3.0);
      write_images(obs, "agentview_image", 10, 4);
      write_double_matrix(demo, "actions", 10, 7, 0.0);
    }
    H5::Group mask = file.createGroup("mask");
    hdf5::write_string_list(mask, "train", {"demo_1", "demo_2"});
    hdf5::write_string_list(mask, "valid", {"demo_3"});
  }
  const std::string out = (dir / "robomimic_out.h5").string();
  ImportOptions options;
  options.format = ImportFormat::kRobomimic;
  ImportResult result = import_files({path}, out, options);
  EXPECT_EQ(result.episodes, 3);
  EpisodeReader reader(out);
  EXPECT_EQ(reader.episodes()[0].task_name, "Lift");
  EXPECT_EQ(reader.dataset_info().masks.at("train"), (std::vector<std::string>{"demo_0", "demo_1"}));
  EXPECT_EQ(reader.dataset_info().masks.at("valid"), (std::vector<std::string>{"demo_2"}));
  Episode e = reader.read("demo_0");
  EXPECT_EQ(e.float_obs.at(kObsState).shape, (std::vector<int64_t>{10, 19}));
  EXPECT_EQ(e.float_obs.at(kObsProprio).shape, (std::vector<int64_t>{10, 9}));
  EXPECT_EQ(e.image_obs.count(kObsAgentviewRgb), 1u);
}

TEST(Import, NonHdf5InputIsAnError) {
  const std::string path = (dir / "not.hdf5").string();
  {
    std::FILE* f = std::fopen(path.c_str(), "w");
    std::fputs("plain text", f);
    std::fclose(f);
  }
  EXPECT_THROW(import_files({path}, (dir / "x.h5").string(), ImportOptions{}), Error);
  EXPECT_THROW(parse_import_format("rlds"), Error);
}

}  // namespace
}  // namespace pace
