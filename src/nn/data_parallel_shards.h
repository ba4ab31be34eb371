#pragma once
// In-process data parallelism for training steps (issue 14): with `threads = N > 1` a training
// batch is split into N contiguous shards; each shard's forward and backward runs on its own
// thread, on its own replica of the model, and the replicas' gradients are summed in shard
// order into the master's before one optimiser step.
//
// Why not LibTorch's intra-op threads: they synchronise at every operator, and the critic's
// and policy's operators are small (tens of microseconds), so on 2 cores two threads were
// 15-30x slower than one (README, issue 14). A shard synchronises once per step.
//
// Numerics: each shard returns its share of the global batch's loss (the same shares the
// multi-process path of src/dist/ computes), so the summed gradient is the full batch's up to
// float summation order; random draws that enter the loss are made for the whole batch before
// sharding (the caller's job), so they do not depend on N. The result is deterministic for a
// seed at a fixed N.
//
// Replicas share the master's parameter and buffer storage (optimiser updates and in-place
// copies reach them at once) and have gradient buffers of their own. While shard threads
// exist LibTorch's own pool is held at one thread (at::set_num_threads is process-wide),
// and every shard thread runs its operators on itself.
// Learning code only (includes LibTorch).
#include <torch/torch.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "core/error.h"

namespace pace::nn {

// N - 1 persistent worker threads; shard 0 runs on the caller's thread. While an instance
// with N > 1 lives, LibTorch's intra-op threads are 1; the previous count comes back after.
class ShardThreads {
 public:
  explicit ShardThreads(int shards);
  ~ShardThreads();
  ShardThreads(const ShardThreads&) = delete;
  ShardThreads& operator=(const ShardThreads&) = delete;

  int shards() const { return shards_; }
  // Runs body(s) for s in [0, shards) concurrently and returns when all are done. An exception
  // of the lowest-numbered failing shard is rethrown, after every shard has finished.
  void run(const std::function<void(int shard)>& body);

 private:
  void worker_loop(int shard);
  int shards_;
  int saved_threads_ = 0;
  std::vector<std::thread> workers_;
  // A dispatch is a few tens of microseconds of work apart from the next (a training step's
  // gradient, clipping and optimiser passes), and waking a thread blocked on a condition
  // variable costs ~0.1 ms here: so a waiting thread first spins for up to kSpin on the atomics
  // below, then blocks. The mutex and condition variables make the blocking path exact.
  static constexpr std::chrono::microseconds kSpin{1000};
  std::mutex mutex_;
  std::condition_variable start_, done_;
  const std::function<void(int)>* body_ = nullptr;
  std::atomic<uint64_t> generation_{0};
  std::atomic<int> pending_{0};
  std::atomic<bool> stopping_{false};
  std::vector<std::exception_ptr> errors_;
};

// [begin, end) of shard `shard` of n items in `shards` contiguous, near-equal parts (the
// first n % shards parts one longer), so that shard order is item order.
std::pair<int64_t, int64_t> shard_bounds(int64_t n, int shard, int shards);

// The parameters and buffers of a module, listed once (Module::parameters() walks the module
// tree and builds a named dictionary at each call: tens of microseconds a step).
struct ModuleTensors {
  std::vector<torch::Tensor> parameters, buffers;
  explicit ModuleTensors(const torch::nn::Module& module)
      : parameters(module.parameters()), buffers(module.buffers()) {}
};
// Fills every defined gradient of `parameters` with zeros (float ones in a plain pass).
void zero_gradients(const std::vector<torch::Tensor>& parameters);
// Points every parameter and buffer of a replica at the storage of the same tensor of the
// master (same architecture; the tensors as ModuleTensors listed them), copying requires_grad,
// and sets the replica's training mode to `training`. Cheap when already linked: a storage
// pointer comparison per tensor.
void link_replica(const ModuleTensors& master, const ModuleTensors& replica, torch::nn::Module& replica_module,
                  bool training);
// Writes the sum of the replicas' gradients of parameter i into the master's, in replica
// (= shard) order (the replicas' stay as they are: ShardReplicas::run_shards zeroes each before
// its shard's next backward). A parameter no replica has a gradient for keeps none, or a zero
// one if it had one (what Optimizer::zero_grad would have left). `master` and every replica are
// the tensors of modules of one architecture.
void write_replica_gradient_sum(const ModuleTensors& master, const std::vector<ModuleTensors>& replicas, size_t i);
// The parameters [begin, end) of `sizes` (element counts) that part `part` of `parts` reduces:
// contiguous runs of near-equal total size, so that the parts' passes take similar time.
std::pair<size_t, size_t> reduction_part(const std::vector<int64_t>& sizes, int part, int parts);

// A master module and N replicas of it, one per shard (with N = 1 the shard's module is the
// master itself). `make` builds a module of the master's architecture; the default CPU
// generator's state is restored after each call, so building replicas draws nothing from the
// caller's random stream. The master runs no forward or backward of its own: its gradient is
// written by reduce_gradients, the sum of the shards' (no zero fill before, no add into it).
template <class Holder>
class ShardReplicas {
 public:
  ShardReplicas(Holder master, int shards, const std::function<Holder()>& make) : master_(std::move(master)) {
    auto generator = at::detail::getDefaultCPUGenerator();
    for (int s = 0; shards > 1 && s < shards; ++s) {
      at::Tensor state;
      {
        std::lock_guard<std::mutex> lock(generator.mutex());
        state = generator.get_state();
      }
      replicas_.push_back(make());
      {
        std::lock_guard<std::mutex> lock(generator.mutex());
        generator.set_state(state);
      }
    }
    master_tensors_ = std::make_unique<ModuleTensors>(*master_);
    for (const auto& r : replicas_) {
      replica_tensors_.emplace_back(*r);
      if (replica_tensors_.back().parameters.size() != master_tensors_->parameters.size())
        throw Error("a shard replica's parameters do not match the master's");
    }
    for (const auto& p : master_tensors_->parameters) parameter_sizes_.push_back(p.numel());
  }
  int shards() const { return replicas_.empty() ? 1 : static_cast<int>(replicas_.size()); }
  Holder& module(int shard) { return replicas_.empty() ? master_ : replicas_.at(static_cast<size_t>(shard)); }
  // Before a step: every replica reads the master's current weights.
  void link() {
    for (size_t s = 0; s < replicas_.size(); ++s)
      link_replica(*master_tensors_, replica_tensors_[s], *replicas_[s], master_->is_training());
  }
  // How a shard's body leaves its module's gradients: added into (a backward; run_shards zeroes
  // them first), or written, every element (the policy's objective_gradient; no zero fill).
  enum class BodyGradients { kAdded, kWritten };
  // One step's gradient over the shards: link(), then body(s) for every shard on `threads`
  // (for kAdded shard s's replica's gradients zeroed first, on its own thread, for its backward
  // to add into), then reduce_gradients over the same threads. With one shard, body(0) on the
  // master.
  void run_shards(ShardThreads& threads, const std::function<void(int shard)>& body,
                  BodyGradients body_gradients = BodyGradients::kAdded) {
    if (threads.shards() != shards())
      throw Error("the shard threads (" + std::to_string(threads.shards()) + ") do not match the replicas (" +
                  std::to_string(shards()) + ")");
    link();
    threads.run([&](int s) {
      if (body_gradients == BodyGradients::kAdded)
        zero_gradients((replicas_.empty() ? *master_tensors_ : replica_tensors_[static_cast<size_t>(s)]).parameters);
      body(s);
    });
    reduce_gradients(&threads);
  }
  // After every shard's backward: the replicas' gradients summed into the master's. Given the
  // shard threads, each thread sums a part of the parameters (the same additions, in the same
  // order, for every element: the same bits as on one thread).
  void reduce_gradients(ShardThreads* threads = nullptr) {
    if (replicas_.empty()) return;
    torch::NoGradGuard no_grad;
    const int parts = threads ? threads->shards() : 1;
    const auto reduce_part = [&](int part) {
      const auto [begin, end] = reduction_part(parameter_sizes_, part, parts);
      for (size_t i = begin; i < end; ++i) write_replica_gradient_sum(*master_tensors_, replica_tensors_, i);
    };
    if (parts > 1) {
      threads->run(reduce_part);
    } else {
      reduce_part(0);
    }
  }

 private:
  Holder master_;
  std::vector<Holder> replicas_;
  std::unique_ptr<ModuleTensors> master_tensors_;
  std::vector<ModuleTensors> replica_tensors_;
  std::vector<int64_t> parameter_sizes_;  // the master's parameters' element counts
};

}  // namespace pace::nn
