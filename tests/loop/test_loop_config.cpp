// LoopConfig overlay and validation, the method registry, the config hash, the run folder.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>
#include <string>

#include "core/error.h"
#include "loop/loop.h"
#include "loop/loop_config.h"
#include "loop/methods.h"
#include "loop/run_folder.h"

using namespace pace;
using namespace pace::loop;

namespace {

std::string error_of(const std::string& text) {
  try {
    LoopConfig::from_string(text, "x.toml");
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(LoopConfig, DefaultsAreThePapersProtocol) {
  LoopConfig c = LoopConfig::from_string("", "empty.toml");
  EXPECT_EQ(c.run.rounds, 4);
  EXPECT_EQ(c.run.seeds.size(), 3u);
  EXPECT_EQ(c.sim.demos_per_task, 10);
  EXPECT_EQ(c.eval.states_per_task, 20);
  EXPECT_EQ(c.eval.first_state, 1000);
  EXPECT_EQ(c.sim.task_ids.size(), 10u);
  // Pretraining at a constant rate, fine-tuning with the cosine (measured, loop_config.h).
  EXPECT_EQ(c.pretrain.lr_schedule, nn::LrSchedule::kConstant);
  EXPECT_EQ(c.policy.lr_schedule, nn::LrSchedule::kCosine);
  EXPECT_EQ(LoopConfig::from_string("[pretrain]\nlr_schedule = \"cosine\"\n", "x.toml").pretrain.lr_schedule,
            nn::LrSchedule::kCosine);
}

TEST(LoopConfig, OverlaysEverySection) {
  LoopConfig c = LoopConfig::from_string(R"(
[run]
rounds = 2
seeds = [5]
methods = ["sft", "pace-no-phase"]
[sim]
tasks = "0,2"
demos_per_task = 3
[critic]
stage1_epochs = 7
[credit]
q_pos = 0.2
[policy]
steps = 33
[router]
boundary = 0.6
[eval]
states_per_task = 5
every_round = false
[credit_eval]
enabled = true
methods = ["pace-no-phase"]
)",
                                         "x.toml");
  EXPECT_EQ(c.run.rounds, 2);
  EXPECT_EQ(c.run.seeds, std::vector<int64_t>{5});
  EXPECT_EQ(c.sim.task_ids, (std::vector<int64_t>{0, 2}));
  EXPECT_EQ(c.critic.stage1_epochs, 7);
  EXPECT_DOUBLE_EQ(c.credit.q_pos, 0.2);
  EXPECT_EQ(c.policy.steps, 33);
  EXPECT_DOUBLE_EQ(c.router.boundary, 0.6);
  EXPECT_EQ(c.eval.states_per_task, 5);
  EXPECT_FALSE(c.eval.every_round);
  EXPECT_TRUE(c.credit_eval.checks("pace-no-phase"));
  EXPECT_FALSE(c.credit_eval.checks("recap"));
  // Without a list, every method; disabled, none.
  LoopConfig d = LoopConfig::from_string("[credit_eval]\nenabled = true\n", "y.toml");
  EXPECT_TRUE(d.eval.every_round);
  EXPECT_TRUE(d.credit_eval.checks("recap"));
  d.credit_eval.enabled = false;
  EXPECT_FALSE(d.credit_eval.checks("recap"));
  // Round R's rollouts start after the demos and the earlier rounds' rollouts.
  EXPECT_EQ(c.rollout_first_state(1), 3);
  EXPECT_EQ(c.rollout_first_state(2), 3 + c.sim.rollouts_per_task);
}

TEST(LoopConfig, BadInputIsOneErrorNamingTheKey) {
  EXPECT_NE(error_of("[run]\nrounds = -1\n").find("run.rounds"), std::string::npos);
  EXPECT_NE(error_of("[credit]\nq_pos = 1.5\n").find("credit.q_pos"), std::string::npos);
  EXPECT_NE(error_of("[credit]\nq_neg = 0.0\n").find("credit.q_neg"), std::string::npos);
  EXPECT_NE(error_of("[run]\nbogus = 1\n").find("run.bogus"), std::string::npos);
  EXPECT_NE(error_of("[nonsense]\na = 1\n").find("nonsense"), std::string::npos);
  EXPECT_NE(error_of("[critic]\nepochs_typo = 3\n").find("epochs_typo"), std::string::npos);
  EXPECT_NE(error_of("[policy]\nsteps = 0\n").find("steps"), std::string::npos);
  EXPECT_NE(error_of("[run]\nmethods = [\"magic\"]\n").find("magic"), std::string::npos);
  EXPECT_NE(error_of("[credit_eval]\nmethods = [\"magic\"]\n").find("credit_eval.methods"), std::string::npos);
  EXPECT_NE(error_of("[eval]\nevery_round = 2\n").find("eval.every_round"), std::string::npos);
  EXPECT_NE(error_of("[run]\nseeds = [1, 1]\n").find("run.seeds"), std::string::npos);
  EXPECT_NE(error_of("[sim]\ntasks = \"99\"\n").find("sim.tasks"), std::string::npos);
  // Training states would reach the validation / evaluation states.
  EXPECT_NE(error_of("[run]\nrounds = 100\n[sim]\nrollouts_per_task = 20\n").find("rollouts_per_task"),
            std::string::npos);
  EXPECT_NE(error_of("[eval]\nfirst_state = 10\n").find("eval.first_state"), std::string::npos);
  // Videos: H.264 wants even sizes, the renderer stops at 512.
  EXPECT_NE(error_of("[eval]\nvideo_size = 15\n").find("eval.video_size"), std::string::npos);
  EXPECT_NE(error_of("[eval]\nvideo_size = 1024\n").find("eval.video_size"), std::string::npos);
  EXPECT_NE(error_of("[eval]\nvideos = 3\n").find("eval.videos"), std::string::npos);
  EXPECT_FALSE(LoopConfig::from_string("", "empty.toml").eval.videos);  // no video work unless asked for
  EXPECT_NE(error_of("[pretrain]\nlr_schedule = \"linear\"\n").find("pretrain.lr_schedule"), std::string::npos);
  // Every message names the file.
  EXPECT_NE(error_of("[run]\nrounds = -1\n").find("x.toml"), std::string::npos);
}

TEST(LoopConfig, Methods) {
  EXPECT_EQ(parse_method_list("sft,recap,pace"), (std::vector<std::string>{"sft", "recap", "pace"}));
  EXPECT_THROW(parse_method_list("sft,nope"), Error);
  EXPECT_THROW(parse_method_list(""), Error);
}

TEST(MethodRegistry, SpecsSayWhatEachMethodDoes) {
  EXPECT_FALSE(method_spec("sft").critic.has_value());
  EXPECT_TRUE(method_spec("sft").round0_only);
  EXPECT_FALSE(method_spec("filtered-bc").critic.has_value());
  EXPECT_EQ(method_spec("filtered-bc").training_set, TrainingSet::kSuccessfulSoFar);
  EXPECT_EQ(method_spec("recap").critic, CriticVariant::kRaw);
  EXPECT_EQ(method_spec("recap").objective, PolicyObjective::kRecap);
  EXPECT_FALSE(method_spec("recap").uses_router());
  EXPECT_EQ(method_spec("pace").critic, CriticVariant::kFull);
  EXPECT_TRUE(method_spec("pace").uses_router());
  EXPECT_EQ(method_spec("pace").training_set, TrainingSet::kLatestRound);
  EXPECT_EQ(method_spec("pace-no-motion").critic, CriticVariant::kNoMotion);
  EXPECT_TRUE(method_spec("pace-no-phase").uses_router());
  EXPECT_EQ(method_spec("pace").display_name, "PACE");
  EXPECT_EQ(method_spec("recap").display_name, "ReCAP");
  EXPECT_EQ(method_spec("sft").display_name, "SFT");
  EXPECT_EQ(method_spec("pace").compared_with, (std::vector<std::string>{"recap", "sft"}));
  EXPECT_EQ(find_method_spec("nope"), nullptr);
  // The curriculum ablation (Table 3) is PACE's alone; the critic ablations route without it.
  for (const auto& m : method_specs()) EXPECT_EQ(m.curriculum_ablated, m.name == "pace") << m.name;
}

// The bound methods: PACE's loop with the credit from elsewhere, and Filtered BC on Delta_R.
TEST(MethodRegistry, BoundMethodsChangeOneThingEach) {
  const MethodSpec& pace = method_spec("pace");
  for (const char* name : {"pace-privileged", "pace-outcome", "pace-heads"}) {
    const MethodSpec& m = method_spec(name);
    EXPECT_EQ(m.critic, pace.critic) << name;
    EXPECT_TRUE(m.uses_router()) << name;
    EXPECT_EQ(m.training_set, pace.training_set) << name;
  }
  EXPECT_EQ(pace.credit_origin, CreditOrigin::kCritic);
  EXPECT_EQ(method_spec("pace-privileged").credit_origin, CreditOrigin::kPrivileged);
  EXPECT_EQ(method_spec("pace-outcome").credit_origin, CreditOrigin::kOutcome);
  EXPECT_EQ(method_spec("pace-heads").credit_origin, CreditOrigin::kCriticHeads);
  const MethodSpec& latest = method_spec("filtered-bc-latest");
  EXPECT_FALSE(latest.critic.has_value());
  EXPECT_EQ(latest.training_set, TrainingSet::kSuccessfulLatest);
  EXPECT_EQ(method_spec("filtered-bc").training_set, TrainingSet::kSuccessfulSoFar);
}

TEST(MethodRegistry, NamesAreUniqueAndInReportOrder) {
  const auto& specs = method_specs();
  ASSERT_GE(specs.size(), 8u);
  std::set<std::string> names;
  for (size_t i = 0; i < specs.size(); ++i) {
    EXPECT_TRUE(names.insert(specs[i].name).second) << specs[i].name;
    EXPECT_FALSE(specs[i].display_name.empty()) << specs[i].name;
    if (i > 0) {
      EXPECT_LT(specs[i - 1].report_order, specs[i].report_order) << specs[i].name;
    }
    // An objective that needs labels needs a critic to make them.
    if (objective_needs_labels(specs[i].objective) || specs[i].uses_router()) {
      EXPECT_TRUE(specs[i].critic.has_value()) << specs[i].name;
    }
    for (const auto& other : specs[i].compared_with) EXPECT_NE(find_method_spec(other), nullptr) << other;
  }
  // Every registered method is accepted by the config, and nothing else.
  for (const auto& m : specs) EXPECT_NO_THROW(check_method(m.name, "run.methods"));
  try {
    check_method("magic", "run.methods");
    FAIL() << "magic is not a method";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("pace-no-temporal"), std::string::npos) << e.what();  // lists the valid ones
  }
}

TEST(RunFolder, PathsAndDiscovery) {
  namespace fs = std::filesystem;
  const fs::path run = fs::temp_directory_path() / ("pace_run_folder_" + std::to_string(::getpid()));
  fs::remove_all(run);
  EXPECT_EQ(method_round_dir(run.string(), "pace", 3, 0), shared_round0_dir(run.string(), 3));
  EXPECT_EQ(method_round_dir(run.string(), "pace", 3, 2), (run / "pace" / "seed_3" / "round_2").string());
  EXPECT_EQ(curriculum_dir("R", "facd"), (fs::path("R") / "curriculum_facd").string());
  fs::create_directories(shared_round0_dir(run.string(), 1));
  fs::create_directories(shared_round0_dir(run.string(), 0));
  for (int r : {1, 2, 10}) fs::create_directories(method_round_dir(run.string(), "pace", 0, r));
  std::ofstream(round_file(method_round_dir(run.string(), "pace", 0, 10), kEvalFile)) << "{}";
  std::ofstream(round_file(method_round_dir(run.string(), "pace", 0, 2), kEvalFile)) << "{}";
  EXPECT_EQ(shared_seeds(run.string()), (std::vector<int64_t>{0, 1}));
  EXPECT_EQ(method_seeds(run.string(), "pace"), (std::vector<int64_t>{0}));
  EXPECT_EQ(method_rounds_with(run.string(), "pace", 0, kEvalFile), (std::vector<int>{2, 10}));  // numeric order
  EXPECT_TRUE(method_seeds(run.string(), "recap").empty());
  fs::remove_all(run);
}

TEST(LoopConfig, HashIdentifiesTheText) {
  EXPECT_EQ(config_hash("a"), config_hash("a"));
  EXPECT_NE(config_hash("[run]\nrounds = 1\n"), config_hash("[run]\nrounds = 2\n"));
  EXPECT_EQ(config_hash("").size(), 16u);
  EXPECT_EQ(config_hash(""), "cbf29ce484222325");  // FNV-1a 64 offset basis
}

TEST(LoopConfig, StudySectionOverlaysAndChecksItsStates) {
  LoopConfig c = LoopConfig::from_string("[study]\nstates_per_task = 7\nfirst_state = 4000\npairs = [\"pace:sft\"]\n");
  EXPECT_EQ(c.study.states_per_task, 7);
  EXPECT_EQ(c.study.first_state, 4000);
  EXPECT_EQ(c.study.pairs, std::vector<std::string>{"pace:sft"});
  EXPECT_NO_THROW(c.validate_study());
  EXPECT_NE(error_of("[study]\nbogus = 1\n").find("bogus"), std::string::npos);
  EXPECT_NE(error_of("[study]\nstates_per_task = 0\n").find("study.states_per_task"), std::string::npos);
  // The defaults miss every state the loop uses; each set, overlapped, is named.
  EXPECT_NO_THROW(LoopConfig::from_string("").validate_study());
  const auto study_error = [](const std::string& text) {
    try {
      LoopConfig::from_string(text).validate_study();
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(study_error("[study]\nfirst_state = 0\n").find("the training states"), std::string::npos);
  EXPECT_NE(study_error("[study]\nfirst_state = 895\nstates_per_task = 6\n").find("the validation states"),
            std::string::npos);
  EXPECT_NE(study_error("[study]\nfirst_state = 1010\n").find("the evaluation states"), std::string::npos);
  EXPECT_NE(study_error("[study]\nfirst_state = 2020\n").find("the pretraining states"), std::string::npos);
  EXPECT_NE(study_error("[study]\nfirst_state = 2020\n").find("study.first_state"), std::string::npos);
}

TEST(LoopConfig, SeedLists) {
  EXPECT_EQ(parse_seed_list("0-3"), (std::vector<int64_t>{0, 1, 2, 3}));
  EXPECT_EQ(parse_seed_list("7,2,2-3"), (std::vector<int64_t>{2, 3, 7}));
  for (const char* bad : {"5-3", "", "a", "-1", "1-x", ","}) {
    EXPECT_THROW(parse_seed_list(bad), Error) << bad;
  }
}
