#include "data/import.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/error.h"
#include "data/episode_store.h"
#include "data/hdf5_io.h"
#include "data/validation.h"
#include "support/error_of.h"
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
// How a rollout file records its outcomes: not at all, a `success` attribute, or sparse rewards.
enum class Recorded { kNothing, kAttribute, kRewards, kDemoRewards };

std::string write_libero_file(const std::string& name, const std::string& instruction, int demos,
                              bool drop_ee_states = false, Recorded recorded = Recorded::kDemoRewards,
                              const std::vector<bool>& success = {}, const std::string& task_stem = "") {
  const std::string path = (dir / name).string();
  H5::H5File file(path, H5F_ACC_TRUNC);
  H5::Group data = file.createGroup("data");
  hdf5::write_string_attr(data, "problem_info", nlohmann::json{{"language_instruction", instruction}}.dump());
  hdf5::write_string_attr(data, "env_args", R"({"env_name": "Libero_Kitchen_Tabletop_Manipulation"})");
  hdf5::write_string_attr(data, "bddl_file_name", "libero/bddl_files/libero_10/" +
                                                      (task_stem.empty() ? name.substr(0, name.size() - 5) : task_stem) +
                                                      ".bddl");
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
    const bool ok = success.empty() || success[static_cast<size_t>(d)];
    if (recorded == Recorded::kAttribute) hdf5::write_int_attr(demo, "success", ok ? 1 : 0);
    if (recorded == Recorded::kDemoRewards || recorded == Recorded::kRewards) {
      std::vector<uint8_t> dones(static_cast<size_t>(T), 0), rewards(static_cast<size_t>(T), 0);
      dones.back() = 1;
      rewards.back() = ok ? 1 : 0;
      hdf5::write_u8_vector(demo, "dones", dones);
      hdf5::write_u8_vector(demo, "rewards", rewards);
    }
  }
  return path;
}

using testing_support::error_of;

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

TEST(Import, RolloutOutcomesFromTheFileGiveAStoreWithTheirSuccessAndSource) {
  const std::vector<bool> outcome = {true, false, false, true};
  auto by_attr = write_libero_file("ROLLOUTS_attr.hdf5", "stack the cups", 4, false, Recorded::kAttribute, outcome);
  auto by_rewards = write_libero_file("ROLLOUTS_rewards.hdf5", "stack the cups", 4, false, Recorded::kRewards,
                                      {false, false, true, true});
  const std::string out = (dir / "rollouts.h5").string();
  ImportOptions options;
  options.source = EpisodeSource::kRollout;
  options.round = 2;
  ImportResult result = import_files({by_attr, by_rewards}, out, options);
  EXPECT_EQ(result.episodes, 8);
  EXPECT_EQ(result.successes, 4);
  EXPECT_EQ(result.outcomes_from_attr, 4);
  EXPECT_EQ(result.outcomes_from_rewards, 4);
  EXPECT_EQ(result.outcomes_from_file, 0);
  EpisodeReader reader(out);
  const std::vector<bool> expected = {true, false, false, true, false, false, true, true};
  for (size_t i = 0; i < 8; ++i) {
    const EpisodeInfo& info = reader.episodes()[i];
    EXPECT_EQ(info.success, expected[i]) << info.name;
    EXPECT_EQ(info.source, EpisodeSource::kRollout);
    EXPECT_EQ(info.round, 2);
    EXPECT_EQ(info.origin_file, i < 4 ? "ROLLOUTS_attr.hdf5" : "ROLLOUTS_rewards.hdf5");
    EXPECT_EQ(info.origin_demo, "demo_" + std::to_string(i % 4));
  }
  EXPECT_TRUE(validate_store(out).ok());
}

TEST(Import, ARolloutWithoutAnOutcomeIsRefusedAndNothingIsWritten) {
  auto silent = write_libero_file("ROLLOUTS_silent.hdf5", "stack the cups", 2, false, Recorded::kNothing);
  const std::string out = (dir / "never_rollouts.h5").string();
  ImportOptions options;
  options.source = EpisodeSource::kRollout;
  EXPECT_EQ(error_of([&] { import_files({silent}, out, options); }),
            silent + ":demo_0: rollout without an outcome: the file records none (no success attribute, no sparse "
                     "0/1 rewards) and no --outcomes file names it (CSV episode,success)");
  EXPECT_FALSE(fs::exists(out));
  // As demonstrations the same file is fine: demonstrations succeed.
  ImportResult demos = import_files({silent}, out, ImportOptions{});
  EXPECT_EQ(demos.successes, 2);
}

TEST(Import, AnOutcomesFileNamesDemosOrFileColonDemo) {
  auto a = write_libero_file("ROUND1_a.hdf5", "stack the cups", 2, false, Recorded::kNothing);
  auto b = write_libero_file("ROUND1_b.hdf5", "stack the cups", 2, false, Recorded::kNothing);
  const std::string csv = (dir / "outcomes.csv").string();
  write_text_file_atomically(csv, "# from the evaluation log\nepisode,success\nROUND1_a.hdf5:demo_0,1\n"
                                  "ROUND1_a.hdf5:demo_1, false\nROUND1_b.hdf5:demo_0,failure\nROUND1_b.hdf5:demo_1,true\n");
  const std::string out = (dir / "round1.h5").string();
  ImportOptions options;
  options.source = EpisodeSource::kRollout;
  options.outcomes_path = csv;
  ImportResult result = import_files({a, b}, out, options);
  EXPECT_EQ(result.outcomes_from_file, 4);
  EpisodeReader reader(out);
  std::vector<bool> got;
  for (const auto& info : reader.episodes()) got.push_back(info.success);
  EXPECT_EQ(got, (std::vector<bool>{true, false, false, true}));

  // A bare demo name in two input files is ambiguous; a name of no input is a typo.
  write_text_file_atomically(csv, "episode,success\ndemo_0,1\n");
  EXPECT_EQ(error_of([&] { import_files({a, b}, (dir / "x.h5").string(), options); }),
            csv + ":demo_0:row 2: names demo_0, which is in several input files (ROUND1_a.hdf5, ROUND1_b.hdf5): write "
                  "FILE:demo_0");
  write_text_file_atomically(csv, "episode,success\ndemo_0,1\ndemo_1,0\ndemo_7,1\n");
  EXPECT_EQ(error_of([&] { import_files({a}, (dir / "x.h5").string(), options); }),
            csv + ":demo_7:row 4: names no episode of the input files (demo names as in the input file, or FILE:DEMO)");
  write_text_file_atomically(csv, "episode,success\ndemo_0,maybe\n");
  EXPECT_EQ(error_of([&] { read_episode_outcomes(csv); }),
            csv + ":demo_0:row 2: success 'maybe' is not 1/0, true/false or success/failure");
  EXPECT_FALSE(fs::exists(dir / "x.h5"));

  // JSON, both forms.
  const std::string json = (dir / "outcomes.json").string();
  write_text_file_atomically(json, R"({"demo_0": true, "demo_1": 0})");
  auto object = read_episode_outcomes(json);
  EXPECT_TRUE(object.at("demo_0").success);
  EXPECT_FALSE(object.at("demo_1").success);
  write_text_file_atomically(json, R"([{"episode": "demo_0", "success": "failure"}, {"episode": "demo_0", "success": 1}])");
  EXPECT_EQ(error_of([&] { read_episode_outcomes(json); }), json + ":demo_0:[1]: given twice (first at [0])");
}

TEST(Import, AnOutcomesFileThatContradictsTheFileIsRefused) {
  auto recorded = write_libero_file("ROLLOUTS_recorded.hdf5", "stack the cups", 1, false, Recorded::kAttribute, {true});
  const std::string csv = (dir / "contradicts.csv").string();
  write_text_file_atomically(csv, "episode,success\ndemo_0,0\n");
  ImportOptions options;
  options.source = EpisodeSource::kRollout;
  options.outcomes_path = csv;
  EXPECT_EQ(error_of([&] { import_files({recorded}, (dir / "y.h5").string(), options); }),
            recorded + ":demo_0: the outcomes file says failure but the file's success attribute says success");
}

TEST(Import, DemonstrationsAndRolloutsOfSeveralFilesLandInOneStoreWithTheirOrigin) {
  auto demos = write_libero_file("TASK_A_demo.hdf5", "open the drawer", 2);
  auto other = write_libero_file("TASK_B_demo.hdf5", "close the drawer", 1);
  // The policy's rollouts of task A: the same task (its BDDL file), another file.
  auto rollouts = write_libero_file("TASK_A_rollouts.hdf5", "open the drawer", 3, false, Recorded::kAttribute,
                                    {false, true, false}, "TASK_A_demo");
  const std::string out = (dir / "mixed.h5").string();
  import_files({demos, other}, out, ImportOptions{});
  ImportOptions as_rollouts;
  as_rollouts.source = EpisodeSource::kRollout;
  as_rollouts.round = 1;
  as_rollouts.append = true;
  ImportResult appended = import_files({rollouts}, out, as_rollouts);
  EXPECT_EQ(appended.episodes, 3);
  EXPECT_EQ(appended.tasks, 1);
  EpisodeReader reader(out);
  ASSERT_EQ(reader.episodes().size(), 6u);
  const EpisodeInfo& last = reader.episodes()[5];
  EXPECT_EQ(last.name, "demo_5");
  EXPECT_EQ(last.origin_file, "TASK_A_rollouts.hdf5");
  EXPECT_EQ(last.origin_demo, "demo_2");
  EXPECT_EQ(last.task_id, reader.episodes()[0].task_id);  // the same task as its demonstrations
  EXPECT_EQ(last.source, EpisodeSource::kRollout);
  EXPECT_FALSE(last.success);
  EXPECT_EQ(reader.episodes()[2].task_id, 1);
  EXPECT_TRUE(validate_store(out).ok());
  auto env_args = nlohmann::json::parse(reader.dataset_info().env_args);
  EXPECT_TRUE(env_args.contains("TASK_A_demo") && env_args.contains("TASK_B_demo"));

  // The same demos again: refused, the store unchanged.
  const auto size_before = fs::file_size(out);
  EXPECT_EQ(error_of([&] { import_files({rollouts}, out, as_rollouts); }),
            rollouts + ":demo_0: already in the store as demo_3 (the same file imported twice?)");
  EXPECT_EQ(fs::file_size(out), size_before);
  EXPECT_EQ(EpisodeReader(out).episodes().size(), 6u);
  as_rollouts.append = true;
  EXPECT_EQ(error_of([&] { import_files({rollouts}, (dir / "none.h5").string(), as_rollouts); }),
            (dir / "none.h5").string() + ":--out: no store to append to (drop --append to write a new one)");
}

TEST(Import, TheFormatIsCheckedAgainstTheFile) {
  auto libero = write_libero_file("FORMAT_demo.hdf5", "x", 1);
  ImportOptions robomimic;
  robomimic.format = ImportFormat::kRobomimic;
  EXPECT_EQ(error_of([&] { import_files({libero}, (dir / "f.h5").string(), robomimic); }),
            libero + ":data:problem_info: this is a LIBERO file (data has problem_info, its language instruction): "
                     "import it with --format libero");
  const std::string plain = (dir / "plain_robomimic.hdf5").string();
  {
    H5::H5File file(plain, H5F_ACC_TRUNC);
    H5::Group data = file.createGroup("data");
    H5::Group demo = data.createGroup("demo_0");
    H5::Group obs = demo.createGroup("obs");
    write_double_matrix(obs, "robot0_eef_pos", 5, 3, 0.0);
    write_double_matrix(demo, "actions", 5, 7, 0.0);
  }
  EXPECT_EQ(error_of([&] { import_files({plain}, (dir / "f.h5").string(), ImportOptions{}); }),
            plain + ":data:problem_info: missing attribute: not a LIBERO file (a robomimic file has no problem_info: "
                    "--format robomimic)");
  EXPECT_FALSE(fs::exists(dir / "f.h5"));
  EXPECT_EQ(source_frame_counts(libero), (std::map<std::string, int64_t>{{"demo_0", 20}}));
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
