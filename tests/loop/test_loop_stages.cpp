// The loop's stages around the method: pretraining (loop/pretrain.h) — disjoint initial
// states, one checkpoint reused by every seed, method and --resume, the refusals of `pace
// policy pretrain` and of SFT from a pretrained checkpoint that does not fit — and `pace
// credit eval` on every round's critic ([credit_eval]), with its table in report.md.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <string>

#include "core/error.h"
#include "data/episode_store.h"
#include "data/labels_store.h"
#include "loop/loop_config.h"
#include "loop/machine_record.h"
#include "credit/cross_fitting.h"
#include "critic/critic.h"
#include "nn/compute_kernels.h"
#include "nn/observation_layout.h"
#include "policy/policy.h"
#include "support/run_command.h"

namespace fs = std::filesystem;
using namespace pace;
using pace::testing_support::run_command;

namespace {

const std::string kPace = PACE_BINARY;

std::string read(const fs::path& p) {
  std::ifstream f(p);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

void write(const fs::path& p, const std::string& text) {
  std::ofstream f(p);
  f << text;
}

// Two seeds, one round, tiny sizes: what the assertions need and no more.
const char* kTinyLoop = R"(
[run]
rounds = 1
seeds = [0, 1]
methods = ["sft", "pace"]
distill_steps = 20
collect_threads = 2
[sim]
tasks = "0,3"
demos_per_task = 2
rollouts_per_task = 2
valid_demos_per_task = 1
[pretrain]
tasks = "0,3"
episodes_per_task = 2
first_state = 3000
steps = 30
[credit]
cross_fit = 2
[credit_eval]
enabled = true
frames_per_episode = 1
rollouts = 2
[observations]
image_size = 16
[features]
episodes_per_task = 1
feature_dim = 8
channels = 4
steps = 10
[critic]
stage1_epochs = 1
stage2_epochs = 1
frame_dim = 16
motion_dim = 16
hidden_dim = 16
base_hidden = 16
correction_hidden = 16
[policy]
steps = 20
batch_size = 32
hidden = [32]
flow_steps = 2
[eval]
states_per_task = 2
videos = true
video_size = 16
)";

std::multimap<int64_t, int64_t> init_states(const fs::path& store) {
  std::multimap<int64_t, int64_t> out;  // task -> init state
  EpisodeReader reader(store.string());
  for (const auto& info : reader.episodes()) out.emplace(info.task_id, info.init_state);
  return out;
}

// Every episode of `expected` has the same credit and conditions in `actual`, and no other.
void expect_same_credit(const LabelsFile& actual, const LabelsFile& expected) {
  ASSERT_EQ(actual.episodes.size(), expected.episodes.size());
  for (const auto& [name, l] : expected.episodes) {
    EXPECT_EQ(actual.episodes.at(name).floats.at("credit"), l.floats.at("credit")) << name;
    EXPECT_EQ(actual.episodes.at(name).ints.at("condition"), l.ints.at("condition")) << name;
  }
}

class PretrainLoop : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("pace_pretrain_test_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    write(dir_ / "tiny.toml", kTinyLoop);
    first_ = run_command(kPace + " --log-level warn loop --config " + (dir_ / "tiny.toml").string() + " --out " +
                         (dir_ / "run").string());
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }
  static fs::path dir_;
  static testing_support::CommandResult first_;
};
fs::path PretrainLoop::dir_;
testing_support::CommandResult PretrainLoop::first_;

TEST_F(PretrainLoop, CorpusDemosValidationAndEvaluationStatesAreDisjoint) {
  ASSERT_EQ(first_.exit_code, 0) << first_.output;
  const fs::path run = dir_ / "run";
  auto corpus = init_states(run / "shared" / "pretrain" / "corpus.h5");
  EXPECT_EQ(corpus.size(), 4u);
  std::set<std::pair<int64_t, int64_t>> pretrain;
  for (auto [task, state] : corpus) pretrain.insert({task, state});
  for (const char* seed : {"seed_0", "seed_1"}) {
    const fs::path r0 = run / "shared" / seed / "round_0";
    for (const char* store : {"demos.h5", "valid.h5", "eval_rollouts.h5"}) {
      for (auto [task, state] : init_states(r0 / store)) {
        EXPECT_EQ(pretrain.count({task, state}), 0u) << seed << "/" << store << " task " << task << " state " << state;
      }
    }
    for (auto [task, state] : init_states(run / "pace" / seed / "round_1" / "rollouts.h5")) {
      EXPECT_EQ(pretrain.count({task, state}), 0u) << seed << " rollouts, task " << task << " state " << state;
    }
  }
}

TEST_F(PretrainLoop, OnePretrainedCheckpointIsFineTunedByEverySeedAndKeptOnResume) {
  ASSERT_EQ(first_.exit_code, 0) << first_.output;
  const fs::path run = dir_ / "run";
  const fs::path pretrained = run / "shared" / "pretrain" / "policy.pt";
  ASSERT_TRUE(fs::exists(pretrained));
  ASSERT_TRUE(fs::exists(run / "shared" / "pretrain" / "pretrain.json"));
  Policy base = Policy::load(pretrained.string());
  EXPECT_EQ(base.objective_history().size(), 1u);
  for (const char* seed : {"seed_0", "seed_1"}) {
    Policy sft = Policy::load((run / "shared" / seed / "round_0" / "policy.pt").string());
    // Pretraining then fine-tuning: two SFT stages in the history, the base's normalisation.
    EXPECT_EQ(sft.objective_history(), (std::vector<std::string>{"sft", "sft"})) << seed;
    EXPECT_EQ(sft.action_mean(), base.action_mean()) << seed;
    EXPECT_EQ(sft.action_std(), base.action_std()) << seed;
  }
  const auto stamp = fs::last_write_time(pretrained);
  const std::string bytes = read(pretrained);
  const std::string corpus_bytes = read(run / "shared" / "pretrain" / "corpus.h5");
  auto resumed = run_command(kPace + " --log-level info loop --config " + (dir_ / "tiny.toml").string() + " --out " +
                             run.string() + " --resume");
  ASSERT_EQ(resumed.exit_code, 0) << resumed.output;
  EXPECT_EQ(fs::last_write_time(pretrained), stamp);
  EXPECT_EQ(read(pretrained), bytes);
  EXPECT_EQ(read(run / "shared" / "pretrain" / "corpus.h5"), corpus_bytes);
  EXPECT_EQ(resumed.output.find("pretraining: multi-task"), std::string::npos) << resumed.output;
}

TEST_F(PretrainLoop, SftFromAPretrainedCheckpointOfAnotherLayoutIsRefused) {
  ASSERT_EQ(first_.exit_code, 0) << first_.output;
  const fs::path rgb = dir_ / "rgb.h5", out = dir_ / "bad_sft.pt";
  auto collected = run_command(kPace + " sim collect --tasks 0 --episodes 1 --obs rgb --image-size 16 --out " + rgb.string());
  ASSERT_EQ(collected.exit_code, 0) << collected.output;
  auto r = run_command(kPace + " policy train --data " + rgb.string() + " --objective sft --steps 5 --init " +
                       (dir_ / "run" / "shared" / "pretrain" / "policy.pt").string() + " --out " + out.string());
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("obs/"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(out));
}

TEST_F(PretrainLoop, EveryRoundsCriticIsCheckedAgainstMonteCarloValuesAndReported) {
  ASSERT_EQ(first_.exit_code, 0) << first_.output;
  const fs::path run = dir_ / "run";
  for (const char* seed : {"seed_0", "seed_1"}) {
    const fs::path file = run / "pace" / seed / "round_1" / "credit_eval.json";
    ASSERT_TRUE(fs::exists(file)) << file;
    const nlohmann::json j = nlohmann::json::parse(read(file));
    // One anchor frame per Delta_R episode (2 tasks x 2 rollouts), two continuations each.
    EXPECT_EQ(j.at("options").at("rollouts").get<int>(), 2);
    EXPECT_EQ(j.at("overall").at("frames").get<int>(), 4);
    EXPECT_EQ(j.at("labels_source").get<std::string>(), "recomputed");
    EXPECT_GE(j.at("continuations").get<int>(), 4);
  }
  auto report = run_command(kPace + " report " + run.string());
  ASSERT_EQ(report.exit_code, 0) << report.output;
  const std::string md = read(run / "report.md");
  EXPECT_NE(md.find("Credit against Monte-Carlo ground truth"), std::string::npos);
  EXPECT_NE(md.find("| PACE | 0 | 1 | 4 |"), std::string::npos) << md;
  EXPECT_NE(md.find("credit_eval_pace.png"), std::string::npos) << md;
}

// [credit] cross_fit = 2: each round of PACE trains two fold critics beside its own, and every
// episode of the training set is labelled by the fold critic that held it out.
TEST_F(PretrainLoop, CrossFittedLabelsComeFromTheFoldCriticsThatHeldTheirEpisodesOut) {
  ASSERT_EQ(first_.exit_code, 0) << first_.output;
  const fs::path round = dir_ / "run" / "pace" / "seed_0" / "round_1";
  for (const char* file : {"critic.pt", "critic.fold0.pt", "critic.fold1.pt", "critic.folds.json"}) {
    EXPECT_TRUE(fs::exists(round / file)) << round / file;
  }
  const nlohmann::json folds = nlohmann::json::parse(read(round / "critic.folds.json"));
  EpisodeReader train((round / "train.h5").string());
  EXPECT_EQ(folds.at("fold_of").size(), train.episodes().size());
  // The loop's labels say so, and `pace credit label --cross-fit` gives the same ones.
  const LabelsFile labels = read_labels((round / "labels.h5").string());
  EXPECT_EQ(labels.number_attrs.at("credit_cross_fit"), 2.0);
  const fs::path relabelled = dir_ / "relabelled.h5";
  auto r = run_command(kPace + " --log-level warn credit label --cross-fit " + (round / "critic.folds.json").string() +
                       " --data " + (round / "train.h5").string() + " --config " + (dir_ / "tiny.toml").string() +
                       " --out " + relabelled.string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  expect_same_credit(read_labels(relabelled.string()), labels);
  for (const EpisodeInfo& info : train.episodes()) {
    EXPECT_TRUE(folds.at("fold_of").contains(episode_identity(info))) << episode_identity(info);
  }
}

// pace-heads is PACE with eq (10) on its critic's phase and progress heads: a resume that adds
// it runs only its loop, and its labels are what `pace credit label --source phase_progress`
// gives with the same round's critic.
TEST_F(PretrainLoop, PhaseProgressCreditMethodLabelsFromItsCriticsHeads) {
  ASSERT_EQ(first_.exit_code, 0) << first_.output;
  const fs::path run = dir_ / "run-heads";
  fs::copy(dir_ / "run", run, fs::copy_options::recursive);
  auto r = run_command(kPace + " --log-level warn loop --config " + (dir_ / "tiny.toml").string() + " --out " +
                       run.string() + " --resume --methods sft,pace,pace-heads");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const fs::path round = run / "pace-heads" / "seed_0" / "round_1";
  const LabelsFile labels = read_labels((round / "labels.h5").string());
  EXPECT_EQ(labels.string_attrs.at("credit_source"), "phase_progress");
  const fs::path relabelled = dir_ / "heads-relabelled.h5";
  r = run_command(kPace + " --log-level warn credit label --critic " + (round / "critic.pt").string() + " --data " +
                  (round / "train.h5").string() + " --config " + (dir_ / "tiny.toml").string() +
                  " --source phase_progress --out " + relabelled.string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  expect_same_credit(read_labels(relabelled.string()), labels);
  // PACE's own labels (the C_hat credit) are not these.
  const LabelsFile pace = read_labels((run / "pace" / "seed_0" / "round_1" / "labels.h5").string());
  EXPECT_EQ(pace.string_attrs.at("credit_source"), "cost");
}

// The run folder records the kernels it was computed on, and a resume on other kernels is
// told and reported (the figures of a seed depend on them: nn/compute_kernels.h).
TEST_F(PretrainLoop, TheKernelsAreRecordedAndAResumeOnOtherKernelsIsReported) {
  ASSERT_EQ(first_.exit_code, 0) << first_.output;
  const fs::path run = dir_ / "run";
  const ComputeKernels here = compute_kernels();
  EXPECT_EQ(loop::read_machine_record(run.string()), (std::vector<ComputeKernels>{here}));

  const fs::path copy = dir_ / "run_moved";
  fs::remove_all(copy);
  fs::copy(run, copy, fs::copy_options::recursive);
  const ComputeKernels elsewhere{"Another CPU", "DEFAULT", "Prescott"};
  write(loop::machine_record_path(copy.string()),
        R"({"starts": [{"cpu": "Another CPU", "torch_kernels": "DEFAULT", "blas_core": "Prescott"}]})");
  auto resumed = run_command(kPace + " --log-level info loop --config " + (dir_ / "tiny.toml").string() + " --out " +
                             copy.string() + " --resume");
  ASSERT_EQ(resumed.exit_code, 0) << resumed.output;
  EXPECT_NE(resumed.output.find("started on other CPU kernels"), std::string::npos) << resumed.output;
  EXPECT_EQ(loop::read_machine_record(copy.string()), (std::vector<ComputeKernels>{elsewhere, here}));

  auto report = run_command(kPace + " report " + copy.string());
  ASSERT_EQ(report.exit_code, 0) << report.output;
  const std::string md = read(copy / "report.md");
  EXPECT_NE(md.find("## Machine\n\nComputed on " + describe(elsewhere)), std::string::npos) << md;
  EXPECT_NE(md.find("Resumed on other kernels: " + describe(here)), std::string::npos) << md;

  // A folder from before the record: its earlier starts are unknown kernels, and told.
  fs::remove(loop::machine_record_path(copy.string()));
  auto old_folder = run_command(kPace + " --log-level info loop --config " + (dir_ / "tiny.toml").string() +
                                " --out " + copy.string() + " --resume");
  ASSERT_EQ(old_folder.exit_code, 0) << old_folder.output;
  EXPECT_NE(old_folder.output.find("started on other CPU kernels"), std::string::npos) << old_folder.output;
  const auto starts = loop::read_machine_record(copy.string());
  ASSERT_EQ(starts.size(), 2u);
  EXPECT_EQ(starts[0].blas_core, "unknown");
  EXPECT_EQ(starts[1], here);

  // An unreadable record: the report is still written, and says so.
  write(loop::machine_record_path(copy.string()), "{not json");
  auto unreadable = run_command(kPace + " report " + copy.string());
  ASSERT_EQ(unreadable.exit_code, 0) << unreadable.output;
  const std::string md2 = read(copy / "report.md");
  EXPECT_NE(md2.find("The machine record could not be read"), std::string::npos) << md2;
  EXPECT_NE(md2.find("## Main table"), std::string::npos) << md2;
  fs::remove_all(copy);
}

// The paper: privileged state "never enter[s] critic or policy observations". Checked on the
// critic checkpoints the loop wrote (their stored layout), not on the config text.
TEST_F(PretrainLoop, TheLoopsCriticReadsCameraFeaturesAndProprioceptionNeverState) {
  ASSERT_EQ(first_.exit_code, 0) << first_.output;
  const fs::path run = dir_ / "run";
  ASSERT_TRUE(fs::exists(run / "shared" / "pretrain" / "visual_encoder.pt"));
  ASSERT_TRUE(fs::exists(run / "shared" / "pretrain" / "encoder_corpus.h5"));
  for (const char* seed : {"seed_0", "seed_1"}) {
    const Critic critic = Critic::load((run / "pace" / seed / "round_1" / "critic.pt").string());
    EXPECT_EQ(critic.layout().key_names(), (std::vector<std::string>{"features", "proprio"})) << seed;
    for (const auto& k : critic.layout().keys) EXPECT_FALSE(loop::is_privileged_obs_key(k.key)) << k.key;
    EXPECT_EQ(critic.layout().at("features").shape, (std::vector<int64_t>{8})) << seed;  // [features] feature_dim
    // Every store the critic reads holds features and, with keep_images off, no camera frames.
    for (const fs::path& store : {run / "shared" / seed / "round_0" / "demos.h5", run / "shared" / seed / "round_0" / "valid.h5",
                                 run / "shared" / seed / "round_0" / "eval_rollouts.h5",
                                 run / "pace" / seed / "round_1" / "rollouts.h5"}) {
      EpisodeReader reader(store.string());
      std::set<std::string> keys;
      for (const auto& k : reader.obs_keys(reader.episodes().front().name)) keys.insert(k.key);
      EXPECT_EQ(keys, (std::set<std::string>{"features", "proprio", "state"})) << store;
    }
  }
  // The policy keeps reading state + proprio (README: deviations).
  const Policy sft = Policy::load((run / "shared" / "seed_0" / "round_0" / "policy.pt").string());
  EXPECT_EQ(sft.layout().key_names(), (std::vector<std::string>{"proprio", "state"}));
  // No store is left waiting for its features.
  for (const auto& entry : fs::recursive_directory_iterator(run)) {
    EXPECT_EQ(entry.path().string().find(".frames.h5"), std::string::npos) << entry.path();
  }
}

// Every shipped loop config: the critic's keys, resolved against everything a loop collection
// records (state, proprio, cameras, features) as the critic's layout is, hold no privileged key.
TEST(PretrainConfig, ShippedConfigsKeepPrivilegedStateOutOfTheCritic) {
  const std::vector<ObsKeyInfo> recorded = {
      {"agentview_rgb", {64, 64, 3}, true}, {"features", {32}, false}, {"proprio", {8}, false}, {"state", {52}, false}};
  for (const char* name : {"quick.toml", "default.toml", "paper.toml", "reproduce.toml"}) {
    const loop::LoopConfig c = loop::LoopConfig::from_file(std::string(PACE_SOURCE_DIR) + "/configs/" + name);
    ASSERT_FALSE(c.critic.encoder.obs_keys.empty()) << name;  // empty would mean "every key", state included
    const nn::ObservationLayout layout =
        nn::choose_observation_layout(recorded, c.critic.encoder.obs_keys, c.critic.encoder.instruction, {name, "", ""});
    for (const auto& k : layout.keys) EXPECT_FALSE(loop::is_privileged_obs_key(k.key)) << name << ": " << k.key;
    EXPECT_TRUE(layout.has("features")) << name;
  }
  // And a config that asks for it is refused, naming the key.
  try {
    loop::LoopConfig::from_string("[observations]\ncritic = [\"state\", \"proprio\"]\n", "o.toml");
    ADD_FAILURE() << "a critic reading state was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("observations.critic"), std::string::npos) << e.what();
  }
  EXPECT_THROW(loop::LoopConfig::from_string("[critic]\nobs_keys = [\"state\"]\n", "o.toml"), Error);
}

TEST_F(PretrainLoop, TheFirstSeedsEvaluationsAreFilmedAndTheReportLinksThem) {
  ASSERT_EQ(first_.exit_code, 0) << first_.output;
  const fs::path run = dir_ / "run";
  const fs::path sft = run / "shared" / "seed_0" / "round_0", pace = run / "pace" / "seed_0" / "round_1";
  for (const fs::path& round : {sft, pace}) {
    const fs::path index = round / "videos" / "videos.json";
    ASSERT_TRUE(fs::exists(index)) << index;
    const nlohmann::json videos = nlohmann::json::parse(read(index)).at("videos");
    ASSERT_FALSE(videos.empty());
    std::set<std::pair<int64_t, bool>> seen;  // [eval] videos: one success and one failure per task at most
    for (const auto& v : videos) {
      EXPECT_TRUE(seen.emplace(v.at("task_id").get<int64_t>(), v.at("success").get<bool>()).second) << v.dump();
      EXPECT_TRUE(fs::exists(round / v.at("video").get<std::string>())) << v.dump();
      EXPECT_TRUE(fs::exists(round / v.at("contact_sheet").get<std::string>())) << v.dump();
      EXPECT_EQ(v.at("critic").get<bool>(), round == pace) << v.dump();  // C_hat only where a critic exists
    }
    EXPECT_TRUE(fs::exists(round / "eval_rollouts.h5"));  // the episodes the videos replay
  }
  // Round 0's evaluation keeps the critic's features (the critics' validation set); the filmed
  // last round keeps actions and state only: its filmed episodes are rendered on a replay.
  auto keys_of = [](const fs::path& store) {
    EpisodeReader reader(store.string());
    std::set<std::string> keys;
    for (const auto& k : reader.obs_keys(reader.episodes().at(0).name)) keys.insert(k.key);
    return keys;
  };
  EXPECT_EQ(keys_of(sft / "eval_rollouts.h5").count("features"), 1u);
  const std::set<std::string> last = keys_of(pace / "eval_rollouts.h5");
  EXPECT_EQ(last.count("features") + last.count("agentview_rgb") + last.count("eye_in_hand_rgb"), 0u);
  EXPECT_EQ(last.count("state"), 1u);
  // Only the first seed is filmed; the other seeds' evaluations keep no episodes.
  EXPECT_FALSE(fs::exists(run / "shared" / "seed_1" / "round_0" / "videos"));
  EXPECT_FALSE(fs::exists(run / "pace" / "seed_1" / "round_1" / "videos"));
  EXPECT_FALSE(fs::exists(run / "pace" / "seed_1" / "round_1" / "eval_rollouts.h5"));
  auto report = run_command(kPace + " report " + run.string());
  ASSERT_EQ(report.exit_code, 0) << report.output;
  const std::string md = read(run / "report.md");
  EXPECT_NE(md.find("## Rollout videos"), std::string::npos) << md;
  EXPECT_NE(md.find("(pace/seed_0/round_1/videos/task"), std::string::npos) << md;
  EXPECT_NE(md.find("(shared/seed_0/round_0/videos/task"), std::string::npos) << md;
}

TEST(PretrainConfig, OverlappingInitialStatesAreRefusedNamingTheKey) {
  for (const char* first : {"0", "850", "901", "1005"}) {
    try {
      loop::LoopConfig::from_string(std::string("[sim]\nvalid_demos_per_task = 4\n[pretrain]\nfirst_state = ") + first +
                                        "\nepisodes_per_task = 30\n",
                                    "p.toml");
      ADD_FAILURE() << "first_state " << first << " was accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("pretrain.first_state"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("overlap"), std::string::npos) << e.what();
    }
  }
  // Disabled pretraining does not care where its states would have been, unless the visual
  // encoder's corpus (the same states) is needed for the critic's features.
  EXPECT_NO_THROW(loop::LoopConfig::from_string(
      "[pretrain]\nenabled = false\nfirst_state = 0\n[observations]\ncritic = [\"proprio\"]\n", "p.toml"));
  EXPECT_THROW(loop::LoopConfig::from_string("[pretrain]\nenabled = false\nfirst_state = 0\n", "p.toml"), Error);
  EXPECT_NO_THROW(loop::LoopConfig::from_string("[pretrain]\nfirst_state = 1020\n", "p.toml"));
}

// The shipped configs parse, and their training, validation, evaluation and pretraining
// initial states are disjoint (checked here from the parsed numbers, not the config text).
TEST(PretrainConfig, ShippedConfigsNameDisjointInitialStates) {
  for (const char* name : {"quick.toml", "default.toml", "paper.toml", "reproduce.toml"}) {
    const loop::LoopConfig c = loop::LoopConfig::from_file(std::string(PACE_SOURCE_DIR) + "/configs/" + name);
    const int64_t training_end = c.rollout_first_state(c.run.rounds + 1);  // demos and every round's rollouts
    const int64_t valid_begin = loop::LoopConfig::kValidFirstState, valid_end = valid_begin + c.sim.valid_demos_per_task;
    const int64_t eval_begin = c.eval.first_state, eval_end = eval_begin + c.eval.states_per_task;
    EXPECT_LE(training_end, valid_begin) << name;
    EXPECT_LE(valid_end, eval_begin) << name;
    ASSERT_TRUE(c.pretrain.enabled) << name;
    EXPECT_GE(c.pretrain.first_state, eval_end) << name;  // the corpus lies above everything else
  }
}

TEST(PretrainConfig, SizesThatCannotRunAreRefused) {
  for (std::string body : {"episodes_per_task = 0", "steps = 0", "noise = -1", "tasks = \"0,99\"", "colour = 1"}) {
    EXPECT_THROW(loop::LoopConfig::from_string("[pretrain]\n" + body + "\n", "p.toml"), Error) << body;
  }
}

TEST(PretrainCli, WritesAPolicyAndKeepsTheCorpusOnlyWhenAsked) {
  const fs::path dir = fs::temp_directory_path() / ("pace_pretrain_ok_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string quick = std::string(PACE_SOURCE_DIR) + "/configs/quick.toml";
  auto r = run_command(kPace + " policy pretrain --config " + quick + " --steps 5 --json --out " + (dir / "a.pt").string() +
                       " --corpus " + (dir / "corpus.h5").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const nlohmann::json j = nlohmann::json::parse(r.output.substr(r.output.find('{')));
  EXPECT_EQ(j.at("episodes").get<int>(), 6);  // quick.toml: tasks 0 and 3, 3 episodes each
  EXPECT_EQ(init_states(dir / "corpus.h5").size(), 6u);
  EXPECT_EQ(Policy::load((dir / "a.pt").string()).objective_history(), std::vector<std::string>{"sft"});
  // A second policy from the kept corpus reuses it; without --corpus nothing but the policy stays.
  r = run_command(kPace + " policy pretrain --config " + quick + " --steps 5 --json --out " + (dir / "b.pt").string() +
                  " --corpus " + (dir / "corpus.h5").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("\"reused_corpus\": true"), std::string::npos) << r.output;
  r = run_command(kPace + " policy pretrain --config " + quick + " --steps 5 --out " + (dir / "c.pt").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_TRUE(fs::exists(dir / "c.pt"));
  EXPECT_EQ(std::distance(fs::directory_iterator(dir), fs::directory_iterator()), 4);  // a, b, c, corpus
  fs::remove_all(dir);
}

TEST(PretrainCli, RefusesAnExistingOutputAndABadConfigWritingNothing) {
  const fs::path dir = fs::temp_directory_path() / ("pace_pretrain_cli_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  write(dir / "bad.toml", "[pretrain]\nsteps = 0\n");
  auto r = run_command(kPace + " policy pretrain --config " + (dir / "bad.toml").string() + " --out " +
                       (dir / "p.pt").string());
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("pretrain.steps"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir / "p.pt"));
  write(dir / "exists.pt", "keep me");
  r = run_command(kPace + " policy pretrain --config " + std::string(PACE_SOURCE_DIR) + "/configs/quick.toml --out " +
                  (dir / "exists.pt").string());
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_EQ(read(dir / "exists.pt"), "keep me");
  EXPECT_EQ(std::distance(fs::directory_iterator(dir), fs::directory_iterator()), 2);
  fs::remove_all(dir);
}

}  // namespace
