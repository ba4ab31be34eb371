// Data-parallel `pace policy train` and `pace critic train` as real processes on one machine:
// two ranks with a global batch B give the weights of one process with batch B; a rank that is
// killed, never joins, or disagrees on WORLD_SIZE makes the other fail in time with the rank
// named and no output; a port in use and a missing MASTER_ADDR are one clear line.
#include <arpa/inet.h>
#include <fcntl.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <torch/torch.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "core/atomic_file.h"
#include "data/episode_store.h"
#include "data/labels_store.h"
#include "support/rank_processes.h"
#include "support/run_command.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
using testing_support::free_port;
using testing_support::read_file;
using testing_support::run_command;
using testing_support::wait_for;
using Clock = std::chrono::steady_clock;
const fs::path dir = testing_support::scratch_dir("dist_training");
const std::string pace_bin = PACE_BINARY;

std::string path_of(const std::string& name) { return (dir / name).string(); }

// Two tasks, six episodes of different lengths, with labels cycling none / positive /
// negative, so that PR-CFG's task-wise weights and FACD's dropout see every case.
void write_data() {
  if (fs::exists(path_of("demos.h5"))) return;
  EpisodeWriter writer = EpisodeWriter::create(path_of("demos.h5"));
  LabelsFile labels;
  const std::vector<int64_t> lengths = {30, 26, 34, 22, 28, 31};
  for (size_t i = 0; i < lengths.size(); ++i) {
    Episode e = testing_support::make_episode(lengths[i], static_cast<int64_t>(i) + 1, i % 3 != 1, 0,
                                              static_cast<int64_t>(i % 2));
    writer.add(e);
    EpisodeLabels l;
    std::vector<int16_t> c(static_cast<size_t>(lengths[i]));
    for (size_t t = 0; t < c.size(); ++t) c[t] = static_cast<int16_t>((t / 3 + i) % 3);
    l.ints["condition"] = c;
    labels.episodes["demo_" + std::to_string(i)] = l;
  }
  writer.commit();
  write_labels(path_of("labels.h5"), labels);
  write_text_file_atomically(path_of("policy.toml"),
                             "[policy]\nsteps = 20\nbatch_size = 16\nobs_dim = 16\nvector_hidden = 16\nkey_embed = 16\n"
                             "hidden = [32]\nchunk_len = 4\nexecute_steps = 2\nflow_steps = 2\nlr = 0.003\n");
  // About 20 optimiser steps over both stages (the last batch of an epoch has one chunk:
  // one rank's share of it is empty).
  write_text_file_atomically(path_of("critic.toml"),
                             "[critic]\nframe_dim = 16\nvector_hidden = 16\nkey_embed = 16\nwindow_radius = 3\n"
                             "temporal_layers = 1\ntemporal_heads = 2\ntemporal_ff = 32\nmotion_dim = 16\n"
                             "hidden_dim = 16\nbase_hidden = 32\ncorrection_hidden = 16\nnum_bins = 51\n"
                             "chunk_len = 16\nchunks_per_batch = 4\nstage1_epochs = 4\nstage2_epochs = 2\n"
                             "patience = 100\n");
}

// Every tensor of a checkpoint by name.
std::map<std::string, torch::Tensor> checkpoint_tensors(const std::string& path) {
  torch::serialize::InputArchive archive;
  archive.load_from(path);
  std::map<std::string, torch::Tensor> out;
  for (const auto& key : archive.keys()) {
    c10::IValue value;
    archive.read(key, value);
    if (value.isTensor()) out[key] = value.toTensor();
  }
  return out;
}

// Attention's key bias (the middle third of in_proj_bias) adds the same number to every
// score of a query, which the softmax cancels: its gradient is zero in exact arithmetic and
// float rounding noise in practice, which Adam's normalisation turns into steps of up to lr.
// Both runs drift there by their own noise, so that slice is set apart (`key_bias`, when
// given, gets its largest difference instead).
torch::Tensor without_key_bias(const std::string& key, const torch::Tensor& t, double* key_bias_diff,
                               const torch::Tensor& other) {
  const std::string suffix = "self_attn.in_proj_bias";
  if (!key_bias_diff || key.size() < suffix.size() || key.compare(key.size() - suffix.size(), suffix.size(), suffix))
    return t - other;
  const int64_t d = t.size(0) / 3;
  torch::Tensor diff = t - other;
  *key_bias_diff = std::max(*key_bias_diff, diff.slice(0, d, 2 * d).abs().max().item<double>());
  return torch::cat({diff.slice(0, 0, d), diff.slice(0, 2 * d, 3 * d)});
}

// The largest difference between two checkpoints' tensors; `where` gets the tensor's name.
double max_abs_difference(const std::string& a, const std::string& b, std::string* where = nullptr,
                          double* key_bias_diff = nullptr) {
  const auto ta = checkpoint_tensors(a), tb = checkpoint_tensors(b);
  EXPECT_EQ(ta.size(), tb.size());
  EXPECT_FALSE(ta.empty());
  double worst = 0.0;
  for (const auto& [key, t] : ta) {
    auto it = tb.find(key);
    if (it == tb.end()) {
      ADD_FAILURE() << "missing " << key;
      continue;
    }
    const double d = without_key_bias(key, t.to(torch::kFloat64), key_bias_diff, it->second.to(torch::kFloat64))
                         .abs()
                         .max()
                         .item<double>();
    if (d > worst && where) *where = key;
    worst = std::max(worst, d);
  }
  return worst;
}

std::string launch(int nproc, const std::string& command) {
  return pace_bin + " launch --nproc " + std::to_string(nproc) + " --master-port " + std::to_string(free_port()) +
         " -- --log-level warn " + command;
}

pid_t spawn(const std::map<std::string, std::string>& env, const std::string& args, const std::string& log) {
  return testing_support::spawn(pace_bin, env, args, log);
}

std::map<std::string, std::string> rank_env(int rank, int world, int port, double timeout_s) {
  return {{"RANK", std::to_string(rank)},
          {"WORLD_SIZE", std::to_string(world)},
          {"LOCAL_RANK", std::to_string(rank)},
          {"MASTER_ADDR", "127.0.0.1"},
          {"MASTER_PORT", std::to_string(port)},
          {"PACE_DIST_TIMEOUT_S", std::to_string(timeout_s)},
          {"OMP_NUM_THREADS", "1"}};
}

class DistTraining : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { write_data(); }
};

std::string policy_train(const std::string& objective, const std::string& out) {
  return "policy train --data " + path_of("demos.h5") + " --labels " + path_of("labels.h5") + " --objective " +
         objective + " --config " + path_of("policy.toml") + " --out " + out;
}

TEST_F(DistTraining, PolicyWeightsMatchOneProcess) {
  // sft: plain mean; prcfg: task-wise weights over the global batch's positives; facd: a
  // random condition dropout per row, which every rank must draw for the whole batch.
  for (const std::string objective : {"sft", "prcfg", "facd"}) {
    const std::string one = path_of("policy_" + objective + "_1.pt"), two = path_of("policy_" + objective + "_2.pt");
    fs::remove(one);
    fs::remove(two);
    auto r = run_command(pace_bin + " --log-level warn " + policy_train(objective, one));
    ASSERT_EQ(r.exit_code, 0) << r.output;
    r = run_command(launch(2, policy_train(objective, two)));
    ASSERT_EQ(r.exit_code, 0) << r.output;
    ASSERT_TRUE(fs::exists(two));
    std::string worst;
    const double diff = max_abs_difference(one, two, &worst);
    EXPECT_LT(diff, 1e-5) << objective << ": " << worst;
    // Not vacuous: a different seed moves the weights far more than that.
    if (objective == "sft") {
      const std::string other = path_of("policy_sft_seed.pt");
      fs::remove(other);
      r = run_command(pace_bin + " --log-level warn " + policy_train(objective, other) + " --seed 9");
      ASSERT_EQ(r.exit_code, 0) << r.output;
      EXPECT_GT(max_abs_difference(one, other), 1e-3);
    }
  }
}

TEST_F(DistTraining, PolicyRunsOnThreeRanksWithAnUnevenSplit) {
  // 16 rows over 3 ranks: 6, 5, 5.
  const std::string one = path_of("policy_sft_1.pt"), three = path_of("policy_sft_3.pt");
  if (!fs::exists(one)) {
    auto r = run_command(pace_bin + " --log-level warn " + policy_train("sft", one));
    ASSERT_EQ(r.exit_code, 0) << r.output;
  }
  fs::remove(three);
  auto r = run_command(launch(3, policy_train("sft", three)));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_LT(max_abs_difference(one, three), 1e-5);
}

TEST_F(DistTraining, CriticWeightsMatchOneProcess) {
  const std::string one = path_of("critic_1.pt"), two = path_of("critic_2.pt");
  fs::remove(one);
  fs::remove(two);
  const std::string command =
      "critic train --data " + path_of("demos.h5") + " --config " + path_of("critic.toml") + " --variant full --out ";
  auto r = run_command(pace_bin + " --log-level warn " + command + one);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = run_command(launch(2, command + two));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("data-parallel over 2 ranks"), std::string::npos) << r.output;
  std::string worst;
  double key_bias = 0.0;
  EXPECT_LT(max_abs_difference(one, two, &worst, &key_bias), 1e-5) << worst;
  // Noise-driven (see without_key_bias): bounded by the steps' lr, far from a real divergence.
  EXPECT_LT(key_bias, 1e-3);
}

// In-process shards (threads = 2, issue 14, nn/data_parallel_shards.h) split each batch as two
// ranks do: one process with two threads gives the weights of one thread up to float
// summation order.
TEST_F(DistTraining, TwoThreadsGiveTheWeightsOfOneThread) {
  write_text_file_atomically(path_of("policy_threads.toml"), read_file(path_of("policy.toml")) + "threads = 2\n");
  for (const std::string objective : {"sft", "facd"}) {
    const std::string one = path_of("policy_" + objective + "_1.pt"), two = path_of("policy_" + objective + "_t2.pt");
    if (!fs::exists(one)) {
      auto r = run_command(pace_bin + " --log-level warn " + policy_train(objective, one));
      ASSERT_EQ(r.exit_code, 0) << r.output;
    }
    fs::remove(two);
    std::string command = policy_train(objective, two);
    command.replace(command.find(path_of("policy.toml")), path_of("policy.toml").size(),
                    path_of("policy_threads.toml"));
    auto r = run_command(pace_bin + " --log-level warn " + command);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    std::string worst;
    EXPECT_LT(max_abs_difference(one, two, &worst), 1e-5) << objective << ": " << worst;
  }
  const std::string one = path_of("critic_1.pt"), two = path_of("critic_t2.pt");
  const std::string command =
      "critic train --data " + path_of("demos.h5") + " --config " + path_of("critic.toml") + " --variant full --out ";
  if (!fs::exists(one)) {
    auto r = run_command(pace_bin + " --log-level warn " + command + one);
    ASSERT_EQ(r.exit_code, 0) << r.output;
  }
  fs::remove(two);
  auto r = run_command(pace_bin + " --log-level warn " + command + two + " --threads 2");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  std::string worst;
  double key_bias = 0.0;
  EXPECT_LT(max_abs_difference(one, two, &worst, &key_bias), 1e-5) << worst;
  EXPECT_LT(key_bias, 1e-3);  // noise-driven, as across ranks (without_key_bias)
}

TEST_F(DistTraining, ARankWithMoreWorkIsWaitedForBeyondTheTimeout) {
  // Three tasks over two ranks: rank 1 waits while rank 0 collects its second task, 50 expert
  // episodes, longer than the 3 s timeout (about 5 s here). A busy rank keeps its heartbeat, so
  // the wait is not a failure; before the heartbeat this run ended with "rank 0 stopped
  // answering during the rollout collection".
  const std::string out = path_of("busy.h5");
  fs::remove(out);
  const auto start = Clock::now();
  auto r = run_command(pace_bin + " launch --nproc 2 --timeout 3 --master-port " + std::to_string(free_port()) +
                       " -- --log-level warn sim collect --tasks 0,1,2 --episodes 50 --policy expert --obs state "
                       "--out " +
                       out);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EpisodeReader reader(out);
  EXPECT_EQ(reader.episodes().size(), 150u);
  EXPECT_GT(std::chrono::duration<double>(Clock::now() - start).count(), 3.0);
}

TEST_F(DistTraining, LabellingAndCriticEvaluationAcrossRanksAreTheOneProcessResult) {
  // Each rank labels a block of the six episodes (3 and 3 over two ranks, 2, 2 and 2 over
  // three); the conditions come from every episode's credit, and the files are equal to the bit.
  const std::string critic = path_of("label_critic.pt");
  if (!fs::exists(critic)) {
    auto r = run_command(pace_bin + " --log-level warn critic train --data " + path_of("demos.h5") + " --config " +
                         path_of("critic.toml") + " --variant full --out " + critic);
    ASSERT_EQ(r.exit_code, 0) << r.output;
  }
  const std::string label =
      "credit label --critic " + critic + " --data " + path_of("demos.h5") + " --q-pos 0.3 --q-neg 0.3 --out ";
  const std::string one = path_of("labels_1.h5");
  fs::remove(one);
  auto r = run_command(pace_bin + " --log-level warn " + label + one);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const LabelsFile a = read_labels(one);
  ASSERT_EQ(a.episodes.size(), 6u);
  int64_t positives = 0;  // the conditions are not all "none"
  for (const auto& [name, l] : a.episodes) {
    for (int16_t c : l.ints.at("condition")) positives += c == 1 ? 1 : 0;
  }
  EXPECT_GT(positives, 0);
  for (int nproc : {2, 3}) {
    const std::string many = path_of("labels_" + std::to_string(nproc) + ".h5");
    fs::remove(many);
    r = run_command(launch(nproc, label + many));
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const LabelsFile b = read_labels(many);
    EXPECT_EQ(b.number_attrs, a.number_attrs) << nproc;
    EXPECT_EQ(b.string_attrs, a.string_attrs) << nproc;
    ASSERT_EQ(b.episodes.size(), a.episodes.size()) << nproc;
    for (const auto& [name, la] : a.episodes) {
      const EpisodeLabels& lb = b.episodes.at(name);
      for (const auto& [key, column] : la.floats) {
        // Bitwise (NaN progress included): compare the bytes.
        const auto& other = lb.floats.at(key);
        ASSERT_EQ(other.size(), column.size()) << name << " " << key;
        EXPECT_EQ(std::memcmp(other.data(), column.data(), column.size() * sizeof(float)), 0) << name << " " << key;
      }
      EXPECT_EQ(lb.ints, la.ints) << name;
    }
    for (int rank = 0; rank < nproc; ++rank) EXPECT_FALSE(fs::exists(many + ".rank" + std::to_string(rank)));
  }

  const std::string eval = "critic eval --critic " + critic + " --data " + path_of("demos.h5") + " --split all --json";
  r = run_command(pace_bin + " --log-level warn " + eval);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::string json_one = r.output;
  r = run_command(launch(2, eval));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(r.output, json_one);
}

// The last line of a command's output (a progress bar may precede it on stderr).
std::string last_line(std::string text) {
  while (!text.empty() && text.back() == '\n') text.pop_back();
  const size_t nl = text.rfind('\n');
  return nl == std::string::npos ? text : text.substr(nl + 1);
}

// Two stores hold the same episodes in the same order: names, attributes, every array.
void expect_same_store(const std::string& a, const std::string& b) {
  const Dataset da = load_dataset(a), db = load_dataset(b);
  ASSERT_EQ(da.episodes.size(), db.episodes.size());
  ASSERT_FALSE(da.episodes.empty());
  for (size_t i = 0; i < da.episodes.size(); ++i) {
    const Episode &x = da.episodes[i], &y = db.episodes[i];
    SCOPED_TRACE(x.info.name);
    EXPECT_EQ(x.info.name, y.info.name);
    EXPECT_EQ(x.info.task_id, y.info.task_id);
    EXPECT_EQ(x.info.init_state, y.info.init_state);
    EXPECT_EQ(x.info.seed, y.info.seed);
    EXPECT_EQ(x.info.success, y.info.success);
    EXPECT_EQ(x.info.round, y.info.round);
    EXPECT_EQ(x.info.num_samples, y.info.num_samples);
    EXPECT_EQ(x.actions.values, y.actions.values);
    EXPECT_EQ(x.phase, y.phase);
    ASSERT_EQ(x.float_obs.size(), y.float_obs.size());
    for (const auto& [key, arr] : x.float_obs) EXPECT_EQ(arr.values, y.float_obs.at(key).values) << key;
  }
}

TEST_F(DistTraining, ShardedCollectionAndEvaluationMatchOneProcess) {
  // Three tasks over two ranks: tasks 0 and 1 on rank 0, task 2 on rank 1.
  const std::string collect =
      "sim collect --tasks 0,1,2 --episodes 2 --policy expert --noise 0.3 --seed 4 --obs state "
      "--round 3 --out ";
  const std::string one = path_of("collect_1.h5"), two = path_of("collect_2.h5");
  fs::remove(one);
  fs::remove(two);
  auto r = run_command(pace_bin + " --log-level warn " + collect + one);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = run_command(launch(2, collect + two));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  expect_same_store(one, two);
  for (int rank = 0; rank < 2; ++rank) EXPECT_FALSE(fs::exists(two + ".rank" + std::to_string(rank) + "-of-2.h5"));

  // A policy trained on them, evaluated with recorded rollouts by one and by two processes.
  const std::string policy = path_of("sim_policy.pt");
  r = run_command(pace_bin + " --log-level warn policy train --data " + one + " --objective sft --config " +
                  path_of("policy.toml") + " --steps 5 --out " + policy);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::string eval = "policy eval --policy " + policy + " --tasks 0,1,2 --trials 2 --seed 2 --json --record ";
  const std::string rec_one = path_of("eval_1.h5"), rec_two = path_of("eval_2.h5");
  fs::remove(rec_one);
  fs::remove(rec_two);
  r = run_command(pace_bin + " --log-level warn " + eval + rec_one);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::string json_one = last_line(r.output);
  r = run_command(launch(2, eval + rec_two));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  // Same trials and outcomes: the JSON differs only in the record path.
  std::string json_two = last_line(r.output);
  ASSERT_NE(json_two.find(rec_two), std::string::npos) << json_two;
  json_two.replace(json_two.find(rec_two), rec_two.size(), rec_one);
  EXPECT_EQ(json_one, json_two);
  expect_same_store(rec_one, rec_two);
}

TEST_F(DistTraining, KilledRankStopsTheOtherWithItsNumberAndNoOutput) {
  const int port = free_port();
  const double timeout_s = 20.0;
  const std::string out = path_of("killed.pt");
  fs::remove(out);
  // Long enough that rank 1 is killed mid-training.
  const std::string args = "--log-level info " + policy_train("sft", out) + " --steps 1000000";
  const pid_t rank0 = spawn(rank_env(0, 2, port, timeout_s), args, path_of("rank0.log"));
  const pid_t rank1 = spawn(rank_env(1, 2, port, timeout_s), args, path_of("rank1.log"));
  // Rank 0 logs once every rank has joined; training starts right after.
  const auto start = Clock::now();
  while (read_file(path_of("rank0.log")).find("data-parallel: 2 ranks") == std::string::npos &&
         std::chrono::duration<double>(Clock::now() - start).count() < 60.0) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  std::this_thread::sleep_for(std::chrono::seconds(2));
  ::kill(rank1, SIGKILL);
  ::waitpid(rank1, nullptr, 0);
  double elapsed_s = 0.0;
  const int code = wait_for(rank0, 3.0 * timeout_s, &elapsed_s);
  const std::string log = read_file(path_of("rank0.log"));
  EXPECT_NE(code, 0) << log;
  EXPECT_NE(code, -1) << "rank 0 did not exit by itself: " << log;
  EXPECT_LT(elapsed_s, timeout_s) << log;
  EXPECT_NE(log.find("pace: error: rank 1 stopped answering"), std::string::npos) << log;
  EXPECT_FALSE(fs::exists(out));
}

TEST_F(DistTraining, LauncherNamesTheRankThatDied) {
  // Under `pace launch`, a rank killed from outside: the launcher says which, the other rank
  // names it too, and the launch fails.
  const std::string out = path_of("launched_killed.pt");
  fs::remove(out);
  const int port = free_port();
  const std::string command = pace_bin + " launch --nproc 2 --timeout 20 --master-port " + std::to_string(port) +
                              " -- " + policy_train("sft", out) + " --steps 1000000";
  const pid_t launcher = spawn({{"OMP_NUM_THREADS", "1"}}, command.substr(pace_bin.size() + 1), path_of("launch.log"));
  const auto start = Clock::now();
  while (read_file(path_of("launch.log")).find("data-parallel: 2 ranks") == std::string::npos &&
         std::chrono::duration<double>(Clock::now() - start).count() < 60.0) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  std::this_thread::sleep_for(std::chrono::seconds(2));
  // Rank 1 is the launcher's child whose environment says RANK=1.
  testing_support::kill_launched_rank(launcher, 1);
  double elapsed_s = 0.0;
  const int code = wait_for(launcher, 60.0, &elapsed_s);
  const std::string log = read_file(path_of("launch.log"));
  EXPECT_NE(code, 0) << log;
  EXPECT_NE(code, -1) << log;
  EXPECT_NE(log.find("pace launch: rank 1 was killed by signal 9"), std::string::npos) << log;
  EXPECT_NE(log.find("rank 1 stopped answering"), std::string::npos) << log;
  EXPECT_FALSE(fs::exists(out));
}

TEST_F(DistTraining, RankThatNeverJoinsIsNamedWithinTheTimeout) {
  const std::string out = path_of("alone.pt");
  fs::remove(out);
  const pid_t rank0 = spawn(rank_env(0, 2, free_port(), 3.0), policy_train("sft", out), path_of("alone.log"));
  double elapsed_s = 0.0;
  const int code = wait_for(rank0, 30.0, &elapsed_s);
  const std::string log = read_file(path_of("alone.log"));
  EXPECT_EQ(code, 1) << log;
  EXPECT_LT(elapsed_s, 10.0);
  EXPECT_NE(log.find("pace: error: rank 1 did not join within 3 s"), std::string::npos) << log;
  EXPECT_FALSE(fs::exists(out));
}

TEST_F(DistTraining, MismatchedWorldSizeIsAnErrorOnBothRanks) {
  const int port = free_port();
  const std::string out = path_of("mismatch.pt");
  const pid_t rank0 = spawn(rank_env(0, 2, port, 10.0), policy_train("sft", out), path_of("mismatch0.log"));
  const pid_t rank1 = spawn(rank_env(1, 3, port, 10.0), policy_train("sft", out), path_of("mismatch1.log"));
  EXPECT_EQ(wait_for(rank0, 30.0), 1);
  EXPECT_EQ(wait_for(rank1, 30.0), 1);
  const std::string log0 = read_file(path_of("mismatch0.log")), log1 = read_file(path_of("mismatch1.log"));
  EXPECT_NE(log0.find("WORLD_SIZE differs between ranks: rank 0 has 2, rank 1 has 3"), std::string::npos) << log0;
  EXPECT_NE(log1.find("WORLD_SIZE"), std::string::npos) << log1;
  EXPECT_FALSE(fs::exists(out));
}

TEST_F(DistTraining, PortInUseAndMissingAddressAreOneLine) {
  // Someone else listens on the port.
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_ANY);
  addr.sin_port = 0;
  ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
  ASSERT_EQ(::listen(fd, 1), 0);
  socklen_t len = sizeof addr;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  const int port = ntohs(addr.sin_port);
  auto r = run_command("RANK=0 WORLD_SIZE=2 MASTER_ADDR=127.0.0.1 MASTER_PORT=" + std::to_string(port) + " " +
                       pace_bin + " " + policy_train("sft", path_of("busy.pt")));
  ::close(fd);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(r.output, "pace: error: MASTER_PORT " + std::to_string(port) +
                          " is already in use on this machine (another job or a stale process?): choose another "
                          "port\n");

  r = run_command("env -u MASTER_ADDR RANK=1 WORLD_SIZE=2 " + pace_bin + " " + policy_train("sft", path_of("x.pt")));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
  EXPECT_NE(r.output.find("MASTER_ADDR is not set"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace pace
