#pragma once
// Pretraining: the stand-in for the paper's pretrained VLA (pi0.5-Base). Round 0 of the
// paper's protocol is a *pretrained* policy fine-tuned on 10 demonstrations per task
// ("Experimental Setup"); here the pretrained policy is a multi-task flow-matching policy
// trained on a corpus the benchmark generates: noisy-expert episodes of every task, on
// initial states disjoint from the demonstrations', the validation and the evaluation
// states (checked by LoopConfig::validate).
//
// One pretrained checkpoint per run folder, shared by every training seed and method, as
// the paper's methods all start from the one pi0.5 checkpoint. Its seed is the config's
// pretrain.seed, not a training seed: the training seeds vary the fine-tuning and what
// follows it. Torch-free header.
//
// Run folder: RUN/shared/pretrain/{corpus.h5, policy.pt, pretrain.json} (loop/run_folder.h).
// Each is complete when it exists under its real name (atomic writes), so --resume never
// retrains it.
#include <string>

#include "loop/loop_config.h"
#include "loop/rank_sync.h"

namespace pace::loop {

struct PretrainPaths {
  std::string corpus;   // episode store of the corpus (.h5)
  std::string policy;   // the pretrained checkpoint (.pt)
  std::string summary;  // pretrain.json: sizes, success rate of the corpus, loss, seconds; "" = none
};

struct PretrainResult {
  int64_t episodes = 0, successes = 0, frames = 0;
  double final_loss = 0.0;
  double collect_s = 0.0, train_s = 0.0;
  bool reused_corpus = false, reused_policy = false;
  std::string to_json() const;
};

// Collects the corpus (unless `paths.corpus` exists) and trains the pretrained policy on it
// (unless `paths.policy` exists), both atomically. The policy has config.policy's
// architecture and batch, objective sft, pretrain.steps optimiser steps and seed
// pretrain.seed. Bad settings (pretraining disabled, no episodes) are a pace::Error naming
// the key before anything is written.
// Across the ranks of `sync` (every rank calls it alike): the corpus is collected sharded, the
// policy trained data-parallel, and rank 0 writes the files; every rank returns the result.
PretrainResult pretrain_policy(const LoopConfig& config, const PretrainPaths& paths, bool progress,
                               const RankSync& sync = RankSync());

}  // namespace pace::loop
