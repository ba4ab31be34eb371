// LoopConfig overlay and validation, method names, config hash, evaluation records.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "core/error.h"
#include "loop/loop.h"
#include "loop/loop_config.h"
#include "loop/loop_eval.h"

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
  EXPECT_NE(error_of("[run]\nseeds = [1, 1]\n").find("run.seeds"), std::string::npos);
  EXPECT_NE(error_of("[sim]\ntasks = \"99\"\n").find("sim.tasks"), std::string::npos);
  // Training states would reach the validation / evaluation states.
  EXPECT_NE(error_of("[run]\nrounds = 100\n[sim]\nrollouts_per_task = 20\n").find("rollouts_per_task"), std::string::npos);
  EXPECT_NE(error_of("[eval]\nfirst_state = 10\n").find("eval.first_state"), std::string::npos);
  // Every message names the file.
  EXPECT_NE(error_of("[run]\nrounds = -1\n").find("x.toml"), std::string::npos);
}

TEST(LoopConfig, Methods) {
  EXPECT_EQ(parse_method_list("sft,recap,pace"), (std::vector<std::string>{"sft", "recap", "pace"}));
  EXPECT_THROW(parse_method_list("sft,nope"), Error);
  EXPECT_THROW(parse_method_list(""), Error);
  EXPECT_FALSE(method_uses_critic("sft"));
  EXPECT_FALSE(method_uses_critic("filtered-bc"));
  EXPECT_EQ(method_critic_variant("recap"), CriticVariant::kRaw);
  EXPECT_EQ(method_critic_variant("pace"), CriticVariant::kFull);
  EXPECT_EQ(method_critic_variant("pace-no-motion"), CriticVariant::kNoMotion);
  EXPECT_TRUE(method_uses_router("pace-no-phase"));
  EXPECT_FALSE(method_uses_router("recap"));
  EXPECT_EQ(guidance_for(PolicyObjective::kFacd, {}).kind, GuidanceKind::kFacd);
  EXPECT_EQ(guidance_for(PolicyObjective::kRecap, {}).kind, GuidanceKind::kPositive);
  EXPECT_EQ(guidance_for(PolicyObjective::kSft, {}).kind, GuidanceKind::kNone);
}

TEST(LoopConfig, HashIdentifiesTheText) {
  EXPECT_EQ(config_hash("a"), config_hash("a"));
  EXPECT_NE(config_hash("[run]\nrounds = 1\n"), config_hash("[run]\nrounds = 2\n"));
  EXPECT_EQ(config_hash("").size(), 16u);
  EXPECT_EQ(config_hash(""), "cbf29ce484222325");  // FNV-1a 64 offset basis
}

TEST(EvalRecord, SuccessRatesAndAvgT) {
  EvalRecord r;
  r.method = "pace";
  r.tasks[0] = {"a", {1, 0, 1, 1}, {100, 400, 120, 140}, 0, 0};
  r.tasks[3] = {"b", {0, 0}, {400, 400}, 0, 0};
  r.finalize();
  EXPECT_DOUBLE_EQ(r.tasks[0].sr, 0.75);
  EXPECT_DOUBLE_EQ(r.tasks[0].avg_t, 120.0);
  EXPECT_TRUE(std::isnan(r.tasks[3].avg_t));
  EXPECT_DOUBLE_EQ(r.avg_sr, 0.375);  // tasks count once each
  EXPECT_DOUBLE_EQ(r.avg_t, 120.0);   // pooled over successful episodes
  EvalRecord back = EvalRecord::from_json(r.to_json());
  EXPECT_DOUBLE_EQ(back.avg_sr, 0.375);
  EXPECT_EQ(back.tasks[3].success, (std::vector<int>{0, 0}));
  EXPECT_THROW(EvalRecord::from_json(nlohmann::json::parse("{\"method\": 1}"), "e.json"), Error);
}
