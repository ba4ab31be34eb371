// `pace credit eval` (issue 11): restoring recorded frames exactly, Monte-Carlo values with a
// known answer, a critic that returns V exactly, determinism, bad input, and the figures
// checked against tests/reference/credit_eval_reference.py (an independent computation of
// MAE, Spearman with average ranks, V-based labels by numpy's linear quantile, precision).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>

#include "core/error.h"
#include "critic/critic.h"
#include "critic/critic_test_data.h"
#include "data/episode_store.h"
#include "eval/credit_eval.h"
#include "rollout_test_policy.h"
#include "sim/action_source.h"
#include "sim/collect.h"
#include "sim/env.h"
#include "sim/tasks/tasks.h"
#include "support/run_command.h"
#include "targets/target_labels.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
using testing_support::kRolloutTask;
using testing_support::run_command;

const fs::path dir = testing_support::scratch_dir("credit_eval");
std::string path_of(const std::string& name) { return (dir / name).string(); }

sim::ActionSourceFactory expert_factory(double noise) {
  return [noise](const std::vector<const sim::Env*>& envs) {
    sim::ExpertSettings settings;
    settings.noise = noise;
    return std::make_unique<sim::ExpertActionSource>(envs, settings);
  };
}

// Expert episodes of `tasks` written to `path` (noise 0: the noiseless expert).
void collect_store(const std::string& path, const std::vector<int64_t>& tasks, int64_t episodes, double noise,
                   uint64_t seed) {
  sim::CollectOptions options;
  options.task_ids = tasks;
  options.episodes_per_task = episodes;
  options.seed = seed;
  options.num_threads = 2;
  EpisodeWriter writer = EpisodeWriter::create(path, sim::sim_env_args(options.env));
  sim::collect_episodes(options, expert_factory(noise), [&](const Episode& e) { writer.add(e); });
  writer.commit();
}

// Per-frame costs from a table (the "critic that returns V exactly"), else the realised return.
struct TableCosts {
  std::map<std::string, std::vector<double>> by_episode;
  const RemainingCostModel* model = nullptr;
  eval::FrameCosts operator()(const Episode& e) const {
    auto it = by_episode.find(e.info.name);
    std::vector<double> c = it != by_episode.end() ? it->second : model->targets(e.info);
    return {c, c, {}};
  }
};

RemainingCostModel cost_model_of(const EpisodeReader& reader) { return RemainingCostModel::fit(reader.episodes(), {}); }

eval::CreditEvalSources expert_sources(const RemainingCostModel& model, const TableCosts& costs, double noise) {
  eval::CreditEvalSources s;
  s.costs = costs;
  s.cost_model = &model;
  s.policy = expert_factory(noise);
  s.read.images = false;
  return s;
}

TEST(CreditEval, RestoreReplaysRecordedObservationsBitForBitOnEveryTask) {
  for (int64_t task_id = 0; task_id < sim::task_count(); ++task_id) {
    SCOPED_TRACE("task " + std::to_string(task_id));
    const std::string path = path_of("replay_" + std::to_string(task_id) + ".h5");
    collect_store(path, {task_id}, 1, 1.0, 11);  // noisy: slips and re-grasps exercise the phase latches
    const Episode e = load_dataset(path).episodes.at(0);
    const int64_t T = e.length();
    ASSERT_GT(T, 3);
    sim::Env env(sim::make_task(task_id), task_id);
    const auto& state = e.float_obs.at(kObsState);
    const auto& proprio = e.float_obs.at(kObsProprio);
    for (int64_t t : {int64_t{0}, int64_t{1}, T / 3, T / 2, T - 1}) {
      env.restore(e.info.init_state, e.actions.row(0), t);
      EXPECT_EQ(env.steps(), t);
      EXPECT_EQ(env.phase(), e.phase[static_cast<size_t>(t)]) << "frame " << t;
      EXPECT_EQ(std::memcmp(env.observation().state.data(), state.row(t), sizeof(float) * sim::kStateSize), 0)
          << "obs/state differs at frame " << t;
      EXPECT_EQ(std::memcmp(env.observation().proprio.data(), proprio.row(t), sizeof(float) * sim::kProprioSize), 0)
          << "obs/proprio differs at frame " << t;
    }
    // From the middle on, the recorded actions lead to the recorded end, success included.
    env.restore(e.info.init_state, e.actions.row(0), T / 2);
    for (int64_t t = T / 2; t < T; ++t) {
      ASSERT_FALSE(env.done()) << "done early at " << t;
      env.step(e.actions.row(t), sim::kActionSize);
    }
    EXPECT_EQ(env.success(), e.info.success);
    EXPECT_TRUE(env.done());
  }
}

// Two halves of a measurement with known noise: x ~ N(0, 1) true values, each half x + e with
// e ~ N(0, sigma^2). A half's Pearson reliability is 1 / (1 + sigma^2), the mean of both
// halves' 1 / (1 + sigma^2 / 2); for normal pairs Spearman's rho_s = (6 / pi) asin(r / 2)
// (Pearson 1907), so the Spearman-Brown figure is 2 rho_s / (1 + rho_s) with that rho_s.
TEST(CreditEval, SplitHalfReliabilityOfAKnownNoiseIsWhatTheorySays) {
  std::mt19937_64 gen(11);
  std::normal_distribution<double> normal(0.0, 1.0);
  for (double sigma : {0.5, 1.0, 2.0}) {
    std::vector<double> a, b;
    for (int i = 0; i < 40000; ++i) {
      const double x = normal(gen);
      a.push_back(x + sigma * normal(gen));
      b.push_back(x + sigma * normal(gen));
    }
    const double r_half = 1.0 / (1.0 + sigma * sigma);
    const double rho_s = 6.0 / M_PI * std::asin(r_half / 2.0);
    EXPECT_NEAR(eval::split_half_reliability(a, b), 2.0 * rho_s / (1.0 + rho_s), 0.01) << "sigma " << sigma;
    // And close to the full measurement's Pearson reliability (ranks lose a little).
    EXPECT_NEAR(eval::split_half_reliability(a, b), 1.0 / (1.0 + sigma * sigma / 2.0), 0.03) << "sigma " << sigma;
  }
  // Pure noise: reliability about 0; identical halves: 1; undefined on constants.
  std::vector<double> u, v;
  for (int i = 0; i < 40000; ++i) {
    u.push_back(normal(gen));
    v.push_back(normal(gen));
  }
  EXPECT_NEAR(eval::split_half_reliability(u, v), 0.0, 0.03);
  EXPECT_DOUBLE_EQ(eval::split_half_reliability(u, u), 1.0);
  EXPECT_TRUE(std::isnan(eval::split_half_reliability({1, 1, 1}, {1, 2, 3})));
}

TEST(CreditEval, StratifiedAnchorsFallOneInEachStratumAndAreSeeded) {
  const auto f = eval::stratified_frames(100, 7, 3);
  ASSERT_EQ(f.size(), 7u);
  for (int64_t i = 0; i < 7; ++i) {
    EXPECT_GE(f[static_cast<size_t>(i)], i * 100 / 7);
    EXPECT_LT(f[static_cast<size_t>(i)], (i + 1) * 100 / 7);
  }
  EXPECT_EQ(eval::stratified_frames(100, 7, 3), f);
  EXPECT_NE(eval::stratified_frames(100, 7, 4), f);
  EXPECT_EQ(eval::stratified_frames(3, 5, 1), (std::vector<int64_t>{0, 1, 2}));
  EXPECT_EQ(eval::parse_anchor_choice("stratified"), eval::AnchorChoice::kStratified);
  EXPECT_THROW(eval::parse_anchor_choice("random"), Error);
}

TEST(CreditEval, FramesIncludePhaseBoundariesAndAreEvenlySpread) {
  std::vector<int16_t> phase(100, 0);
  for (size_t t = 30; t < 100; ++t) phase[t] = 1;
  for (size_t t = 70; t < 100; ++t) phase[t] = 2;
  EXPECT_EQ(eval::credit_eval_frames(phase, 2), (std::vector<int64_t>{30, 70}));
  EXPECT_EQ(eval::credit_eval_frames(phase, 1), (std::vector<int64_t>{30}));
  EXPECT_EQ(eval::credit_eval_frames(phase, 4), (std::vector<int64_t>{12, 30, 37, 70}));
  const auto five = eval::credit_eval_frames(phase, 5);
  EXPECT_EQ(five.size(), 5u);
  EXPECT_TRUE(std::is_sorted(five.begin(), five.end()));
  EXPECT_TRUE(std::count(five.begin(), five.end(), 30) && std::count(five.begin(), five.end(), 70));
  EXPECT_EQ(eval::credit_eval_frames(std::vector<int16_t>(6, 0), 10), (std::vector<int64_t>{0, 1, 2, 3, 4, 5}));
  EXPECT_TRUE(eval::credit_eval_frames({}, 3).empty());
}

TEST(CreditEval, NoiselessExpertHasTheRemainingRecordedLengthAsValue) {
  const std::string path = path_of("noiseless.h5");
  collect_store(path, {kRolloutTask}, 2, 0.0, 1);
  EpisodeReader reader(path);
  const RemainingCostModel model = cost_model_of(reader);
  TableCosts costs;
  costs.model = &model;
  eval::CreditEvalOptions options;
  options.frames_per_episode = 4;
  options.rollouts = 2;
  options.num_envs = 4;
  const eval::CreditEvalResult r = eval::evaluate_credit(reader, expert_sources(model, costs, 0.0), options);
  ASSERT_EQ(r.frames.size(), 8u);
  for (const eval::CreditEvalFrame& f : r.frames) {
    ASSERT_TRUE(f.success);
    // gamma 1, success: eq (2) is the number of steps left. The expert restarted mid-episode
    // replans from its subgoal's first stage, so it may take a few steps more or less.
    const double remaining = static_cast<double>(f.length - f.frame);
    EXPECT_NEAR(f.value_mc, remaining, 0.05 * static_cast<double>(f.length) + 2.0) << f.episode << " frame " << f.frame;
    EXPECT_EQ(f.value_mc_success, 1.0);
    EXPECT_DOUBLE_EQ(f.realised, remaining);
  }
  // The realised return is a critic here: its error against V is the outcome noise, here ~0.
  EXPECT_LT(r.overall.mae_hat_mc, 0.05 * 300);
  EXPECT_DOUBLE_EQ(r.overall.mae_hat_realised, 0.0);
}

// One noisy store shared by the tests below (task 3, two episodes).
struct NoisyStore {
  std::string path;
  std::unique_ptr<EpisodeReader> reader;
  RemainingCostModel model;
};
const NoisyStore& noisy_store() {
  static const NoisyStore s = [] {
    NoisyStore out;
    out.path = path_of("noisy.h5");
    collect_store(out.path, {kRolloutTask}, 2, 1.0, 7);
    out.reader = std::make_unique<EpisodeReader>(out.path);
    out.model = cost_model_of(*out.reader);
    return out;
  }();
  return s;
}

TEST(CreditEval, SameSeedSameNumbersWhateverTheThreads) {
  const NoisyStore& s = noisy_store();
  TableCosts costs;
  costs.model = &s.model;
  eval::CreditEvalOptions options;
  options.frames_per_episode = 3;
  options.rollouts = 3;
  options.seed = 4;
  options.num_threads = 1;
  const std::string a = eval::evaluate_credit(*s.reader, expert_sources(s.model, costs, 1.0), options).to_json();
  options.num_threads = 3;
  const std::string b = eval::evaluate_credit(*s.reader, expert_sources(s.model, costs, 1.0), options).to_json();
  EXPECT_EQ(a, b);
  options.seed = 5;
  const std::string c = eval::evaluate_credit(*s.reader, expert_sources(s.model, costs, 1.0), options).to_json();
  EXPECT_NE(a, c);  // the noisy expert's continuations do depend on the seed
}

// Every frame an anchor, so that the critic's labels (over all frames) and V's (over the
// anchors) are quantiles of the same set; then a critic that returns V is exact.
TEST(CreditEval, CriticThatReturnsVGetsMaeZeroAndPrecisionOne) {
  NoisyStore s;  // one episode: every frame of it is estimated, twice
  s.path = path_of("exact.h5");
  collect_store(s.path, {kRolloutTask}, 1, 1.0, 7);
  s.reader = std::make_unique<EpisodeReader>(s.path);
  s.model = cost_model_of(*s.reader);
  eval::CreditEvalOptions options;
  options.frames_per_episode = 100000;  // all frames
  options.rollouts = 2;
  options.seed = 9;
  options.credit.demos_positive = false;  // expert episodes: protection would make every frame positive
  options.credit.rho_fail = 1.0;
  TableCosts first;
  first.model = &s.model;
  const eval::CreditEvalResult r1 = eval::evaluate_credit(*s.reader, expert_sources(s.model, first, 1.0), options);
  TableCosts exact;
  exact.model = &s.model;
  for (const eval::CreditEvalFrame& f : r1.frames) {
    auto& column = exact.by_episode[f.episode];
    column.resize(static_cast<size_t>(f.length));
    column[static_cast<size_t>(f.frame)] = f.value_mc;
  }
  const eval::CreditEvalResult r2 = eval::evaluate_credit(*s.reader, expert_sources(s.model, exact, 1.0), options);
  ASSERT_EQ(r2.frames.size(), r1.frames.size());
  for (size_t i = 0; i < r1.frames.size(); ++i) ASSERT_EQ(r2.frames[i].value_mc, r1.frames[i].value_mc);
  EXPECT_DOUBLE_EQ(r2.overall.mae_hat_mc, 0.0);
  EXPECT_DOUBLE_EQ(r2.overall.mae_raw_mc, 0.0);
  EXPECT_NEAR(r2.overall.credit_spearman, 1.0, 1e-12);
  // One episode: no resampling of episodes, no interval; the interior frames are exact too.
  EXPECT_TRUE(std::isnan(r2.overall.credit_spearman_lo));
  EXPECT_GT(r2.overall.interior_frames, 0);
  EXPECT_LT(r2.overall.interior_frames, r2.overall.frames);
  EXPECT_NEAR(r2.overall.interior_spearman, 1.0, 1e-12);
  int64_t interior = 0;
  for (const eval::CreditEvalFrame& f : r2.frames) interior += f.interior ? 1 : 0;
  EXPECT_EQ(interior, r2.overall.interior_frames);
  EXPECT_GT(r2.overall.positives, 0);
  EXPECT_GT(r2.overall.negatives, 0);
  EXPECT_DOUBLE_EQ(r2.overall.positive_precision, 1.0);
  EXPECT_DOUBLE_EQ(r2.overall.negative_precision, 1.0);
  // The realised-return "critic" is not exact: outcome noise shows up against V.
  EXPECT_GT(r1.overall.mae_hat_mc, 0.0);
  EXPECT_DOUBLE_EQ(r1.overall.mae_hat_mc, r1.overall.mae_realised_mc);
}

// A cost function whose C_hat is the realised return but whose credit cost is V: the MAEs are
// the realised return's, the credit (eq (10) on credit_cost) is exact.
TEST(CreditEval, CreditCostReplacesCHatInTheCreditOnly) {
  NoisyStore s;
  s.path = path_of("credit_cost.h5");
  collect_store(s.path, {kRolloutTask}, 1, 1.0, 7);
  s.reader = std::make_unique<EpisodeReader>(s.path);
  s.model = cost_model_of(*s.reader);
  eval::CreditEvalOptions options;
  options.frames_per_episode = 20;  // V is known at each anchor t and at t + H, all eq (10) needs there
  options.rollouts = 2;
  options.seed = 9;
  options.credit.demos_positive = false;
  options.credit.rho_fail = 1.0;
  TableCosts realised;
  realised.model = &s.model;
  const eval::CreditEvalResult r1 = eval::evaluate_credit(*s.reader, expert_sources(s.model, realised, 1.0), options);
  std::map<std::string, std::vector<double>> v;
  for (const eval::CreditEvalFrame& f : r1.frames) {
    auto& column = v[f.episode];
    column.resize(static_cast<size_t>(f.length));
    column[static_cast<size_t>(f.frame)] = f.value_mc;
    if (f.frame + options.credit.horizon < f.length) {
      column[static_cast<size_t>(f.frame + options.credit.horizon)] = f.bootstrap_mc;
    }
  }
  eval::CreditEvalSources sources = expert_sources(s.model, realised, 1.0);
  const RemainingCostModel* model = &s.model;
  sources.costs = [v, model](const Episode& e) {
    std::vector<double> y = model->targets(e.info);
    return eval::FrameCosts{y, y, v.at(e.info.name)};
  };
  const eval::CreditEvalResult r2 = eval::evaluate_credit(*s.reader, sources, options);
  EXPECT_DOUBLE_EQ(r2.overall.mae_hat_mc, r1.overall.mae_hat_mc);  // C_hat still the realised return
  EXPECT_GT(r2.overall.mae_hat_mc, 0.0);
  EXPECT_NEAR(r2.overall.credit_spearman, 1.0, 1e-12);
  EXPECT_TRUE(std::isnan(r1.overall.credit_spearman));  // eq (10) on the realised return is 0 everywhere
  // A credit cost of the wrong length is one clear error.
  sources.costs = [model](const Episode& e) {
    std::vector<double> y = model->targets(e.info);
    return eval::FrameCosts{y, y, std::vector<double>(3, 0.0)};
  };
  EXPECT_THROW(eval::evaluate_credit(*s.reader, sources, options), Error);
}

TEST(CreditEval, FiguresMatchTheIndependentReference) {
  if (std::system("/usr/bin/python3 -c 'import json' 2>/dev/null") != 0) GTEST_SKIP() << "python3 missing";
  const NoisyStore& s = noisy_store();
  // A critic with an error that varies by frame, so that ranks and labels disagree somewhere.
  TableCosts costs;
  costs.model = &s.model;
  for (const EpisodeInfo& info : s.reader->episodes()) {
    std::vector<double> c = s.model.targets(info);
    for (size_t t = 0; t < c.size(); ++t) c[t] += 15.0 * std::sin(0.37 * static_cast<double>(t));
    costs.by_episode[info.name] = c;
  }
  eval::CreditEvalOptions options;
  options.frames_per_episode = 12;
  options.rollouts = 2;
  options.seed = 2;
  const eval::CreditEvalResult r = eval::evaluate_credit(*s.reader, expert_sources(s.model, costs, 1.0), options);
  const std::string json_path = path_of("figures.json");
  std::ofstream(json_path) << r.to_json();
  const std::string script = std::string(PACE_SOURCE_DIR) + "/tests/reference/credit_eval_reference.py";
  EXPECT_EQ(std::system(("/usr/bin/python3 " + script + " " + json_path).c_str()), 0);
}

TEST(CreditEval, BadInputIsOneClearError) {
  const NoisyStore& s = noisy_store();
  TableCosts costs;
  costs.model = &s.model;
  eval::CreditEvalOptions options;
  options.rollouts = 1;  // N < 2: no split halves
  try {
    eval::evaluate_credit(*s.reader, expert_sources(s.model, costs, 1.0), options);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("--rollouts must be at least 2"), std::string::npos) << e.what();
  }
  // A store without init states (as an imported LIBERO file).
  Dataset d = load_dataset(s.path);
  const std::string bare = path_of("no_init_state.h5");
  {
    EpisodeWriter w = EpisodeWriter::create(bare);
    for (Episode e : d.episodes) {
      e.info.init_state = -1;
      w.add(e);
    }
    w.commit();
  }
  EpisodeReader bare_reader(bare);
  options.rollouts = 2;
  try {
    eval::evaluate_credit(bare_reader, expert_sources(s.model, costs, 1.0), options);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("init_state"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("demo_0"), std::string::npos) << e.what();
  }
}

// Through the built program: text, JSON, --out, and bad input as one line, exit 1, no file.
struct CliFiles {
  std::string data, critic, policy, wrong_policy;
};
const CliFiles& cli_files() {
  static const CliFiles f = [] {
    CliFiles out{path_of("cli_data.h5"), path_of("cli_critic.pt"), path_of("cli_policy.pt"), path_of("cli_wrong.pt")};
    collect_store(out.data, {kRolloutTask}, 2, 0.5, 3);
    Dataset data = load_dataset(out.data);
    testing_support::train_tiny_policy(data, PolicyObjective::kSft).save(out.policy);
    // A policy of another observation layout: obs/state [5] of synthetic episodes.
    Dataset synthetic;
    for (int64_t i = 0; i < 2; ++i) {
      Episode e = testing_support::make_episode(20, i + 1, true, 0, kRolloutTask);
      e.info.name = "demo_" + std::to_string(i);
      synthetic.episodes.push_back(e);
    }
    PolicyConfig config = testing_support::tiny_policy_config(PolicyObjective::kSft);
    config.steps = 3;
    Policy::train(synthetic, policy_train_request(config, "synthetic.h5")).save(out.wrong_policy);
    CriticConfig critic_config = critic_test::small_config(CriticVariant::kFull);
    critic_config.stage1_epochs = 2;
    critic_config.stage2_epochs = 1;
    Critic::train({{out.data, data}}, critic_config).save(out.critic);
    return out;
  }();
  return f;
}

void expect_one_error_line(const testing_support::CommandResult& r, const std::string& needle) {
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
  EXPECT_EQ(r.output.rfind("pace: error:", 0), 0u) << r.output;
  EXPECT_NE(r.output.find(needle), std::string::npos) << r.output;
}

TEST(CreditEvalCli, TextJsonAndOut) {
  const CliFiles& f = cli_files();
  const std::string base = std::string(PACE_BINARY) + " credit eval --critic " + f.critic + " --policy " + f.policy +
                           " --data " + f.data + " --frames-per-episode 2 --rollouts 2 --seed 1";
  const std::string out = path_of("cli_result.json");
  auto text = run_command(base + " --threads 1 --out " + out);
  ASSERT_EQ(text.exit_code, 0) << text.output;
  EXPECT_NE(text.output.find("overall"), std::string::npos) << text.output;
  EXPECT_NE(text.output.find("task  3"), std::string::npos) << text.output;
  ASSERT_TRUE(fs::exists(out));
  auto json = run_command(base + " --threads 2 --json");
  ASSERT_EQ(json.exit_code, 0) << json.output;
  std::string last = json.output;
  while (!last.empty() && last.back() == '\n') last.pop_back();
  last = last.substr(last.rfind('\n') == std::string::npos ? 0 : last.rfind('\n') + 1);
  nlohmann::json j = nlohmann::json::parse(last);
  std::ifstream in(out);
  nlohmann::json written = nlohmann::json::parse(in);
  EXPECT_EQ(j, written);  // --threads does not change a number
  EXPECT_EQ(j.at("frames").size(), 4u);
  EXPECT_EQ(j.at("continuations").get<int64_t>(), j.at("value_frames").get<int64_t>() * 2);
  for (const char* key : {"mae_hat_mc", "mae_raw_mc", "mae_hat_realised", "mae_raw_realised", "mae_realised_mc",
                          "credit_spearman", "positive_precision", "negative_precision"}) {
    EXPECT_TRUE(j.at("overall").contains(key)) << key;
  }
  auto help = run_command(std::string(PACE_BINARY) + " credit eval --help");
  EXPECT_NE(help.output.find("Example: pace credit eval"), std::string::npos) << help.output;
}

// The critic's credit from its phase and progress heads: --source, or the labels' own source.
TEST(CreditEvalCli, SourcePhaseProgressChangesTheCriticsCreditOnly) {
  const CliFiles& f = cli_files();
  const std::string base = std::string(PACE_BINARY) + " credit eval --critic " + f.critic + " --policy " + f.policy +
                           " --data " + f.data + " --frames-per-episode 2 --rollouts 2 --seed 1 --json";
  auto last_json = [](const std::string& output) {
    std::string last = output;
    while (!last.empty() && last.back() == '\n') last.pop_back();
    return nlohmann::json::parse(last.substr(last.rfind('\n') == std::string::npos ? 0 : last.rfind('\n') + 1));
  };
  auto cost = run_command(base);
  auto heads = run_command(base + " --source phase_progress");
  ASSERT_EQ(cost.exit_code, 0) << cost.output;
  ASSERT_EQ(heads.exit_code, 0) << heads.output;
  const nlohmann::json jc = last_json(cost.output), jh = last_json(heads.output);
  EXPECT_EQ(jc.at("options").at("source"), "cost");
  EXPECT_EQ(jh.at("options").at("source"), "phase_progress");
  ASSERT_EQ(jc.at("frames").size(), jh.at("frames").size());
  bool credit_differs = false;
  for (size_t i = 0; i < jc.at("frames").size(); ++i) {
    const auto& a = jc.at("frames")[i];
    const auto& b = jh.at("frames")[i];
    EXPECT_EQ(a.at("value_mc"), b.at("value_mc"));  // the same continuations
    EXPECT_EQ(a.at("cost_hat"), b.at("cost_hat"));
    credit_differs |= a.at("credit_critic") != b.at("credit_critic");
  }
  EXPECT_TRUE(credit_differs);
  // Labels made with the phase-progress source carry it, and the evaluation follows them.
  const std::string labels = path_of("pp_labels.h5");
  auto label = run_command(std::string(PACE_BINARY) + " credit label --critic " + f.critic + " --data " + f.data +
                           " --out " + labels + " --source phase_progress");
  ASSERT_EQ(label.exit_code, 0) << label.output;
  auto with_labels = run_command(base + " --labels " + labels);
  ASSERT_EQ(with_labels.exit_code, 0) << with_labels.output;
  EXPECT_EQ(last_json(with_labels.output).at("options").at("source"), "phase_progress");
}

TEST(CreditEvalCli, BadInputIsOneLineExitOneAndNothingWritten) {
  const CliFiles& f = cli_files();
  const std::string out = path_of("cli_bad.json");
  auto cmd = [&](const std::string& policy, const std::string& data, const std::string& extra) {
    return std::string(PACE_BINARY) + " credit eval --critic " + f.critic + " --policy " + policy + " --data " + data +
           " --frames-per-episode 2 --out " + out + " " + extra;
  };
  expect_one_error_line(run_command(cmd(f.policy, f.data, "--rollouts 1")), "--rollouts must be at least 2");
  expect_one_error_line(run_command(cmd(f.wrong_policy, f.data, "--rollouts 2")), "the policy reads obs/");
  const std::string bare = path_of("cli_no_init.h5");
  {
    Dataset d = load_dataset(f.data);
    EpisodeWriter w = EpisodeWriter::create(bare);
    for (Episode e : d.episodes) {
      e.info.init_state = -1;
      w.add(e);
    }
    w.commit();
  }
  expect_one_error_line(run_command(cmd(f.policy, bare, "--rollouts 2")), "no init_state");
  EXPECT_FALSE(fs::exists(out));
  for (const auto& entry : fs::directory_iterator(dir)) {
    EXPECT_EQ(entry.path().filename().string().find("cli_bad.json"), std::string::npos) << entry.path();
  }
}

}  // namespace
}  // namespace pace
