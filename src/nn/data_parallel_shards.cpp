#include "nn/data_parallel_shards.h"

#include <algorithm>

#ifdef _OPENMP
#include <omp.h>
#endif

#include "core/error.h"
#include "nn/torch_runtime.h"

namespace pace::nn {

namespace {
// Spins until done() or `budget` has passed; true when done() held. Between bursts of checks
// it yields the core: when threads outnumber free cores (the test suite at -j2, another
// process), the thread being waited for may need this one's core, and a spin that never
// yields burns a whole time slice (measured: back-to-back runs at ~2 ms each instead of µs).
template <class Done>
bool spin_until(const Done& done, std::chrono::microseconds budget) {
  const auto deadline = std::chrono::steady_clock::now() + budget;
  for (;;) {
    for (int i = 0; i < 64; ++i) {
      if (done()) return true;
#if defined(__x86_64__) || defined(__i386__)
      __builtin_ia32_pause();
#endif
    }
    if (std::chrono::steady_clock::now() >= deadline) return done();
    std::this_thread::yield();
  }
}
}  // namespace

ShardThreads::ShardThreads(int shards) : shards_(shards) {
  if (shards < 1) throw Error("shards must be positive, got " + std::to_string(shards));
  if (shards_ == 1) return;
  saved_threads_ = torch_threads();
  set_torch_threads(1);
  errors_.resize(static_cast<size_t>(shards_));
  for (int s = 1; s < shards_; ++s) workers_.emplace_back([this, s] { worker_loop(s); });
}

ShardThreads::~ShardThreads() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_.store(true);
  }
  start_.notify_all();
  for (auto& w : workers_) w.join();
  if (saved_threads_ > 0) set_torch_threads(saved_threads_);
}

void ShardThreads::worker_loop(int shard) {
#ifdef _OPENMP
  // OpenMP's thread count is per thread: a new thread starts at the machine's core count, and
  // the OpenMP BLAS would split this shard's GEMMs over the cores the other shards run on.
  omp_set_num_threads(1);
#endif
  uint64_t seen = 0;
  for (;;) {
    const std::function<void(int)>* body = nullptr;
    const auto arrived = [&] {
      return stopping_.load(std::memory_order_acquire) || generation_.load(std::memory_order_acquire) != seen;
    };
    if (!spin_until(arrived, kSpin)) {
      std::unique_lock<std::mutex> lock(mutex_);
      start_.wait(lock, arrived);
    }
    {
      // body_ was written before generation_ under the mutex; reading both under it keeps the
      // pair consistent whichever path saw the new generation.
      std::lock_guard<std::mutex> lock(mutex_);
      if (stopping_.load()) return;
      seen = generation_.load();
      body = body_;
    }
    std::exception_ptr error;
    try {
      (*body)(shard);
    } catch (...) {
      error = std::current_exception();
    }
    errors_[static_cast<size_t>(shard)] = error;
    if (pending_.fetch_sub(1, std::memory_order_acq_rel) == 1) {
      // Under the mutex, so that a caller between its check and its wait cannot miss this.
      std::lock_guard<std::mutex> lock(mutex_);
      done_.notify_one();
    }
  }
}

void ShardThreads::run(const std::function<void(int)>& body) {
  if (shards_ == 1) {
    body(0);
    return;
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    body_ = &body;
    pending_.store(shards_ - 1, std::memory_order_relaxed);
    generation_.fetch_add(1, std::memory_order_release);
  }
  start_.notify_all();
  std::exception_ptr first;
  try {
    body(0);
  } catch (...) {
    first = std::current_exception();
  }
  const auto finished = [&] { return pending_.load(std::memory_order_acquire) == 0; };
  std::unique_lock<std::mutex> lock(mutex_, std::defer_lock);
  if (!spin_until(finished, kSpin)) {
    lock.lock();
    done_.wait(lock, finished);
  } else {
    lock.lock();
  }
  body_ = nullptr;
  for (int s = 1; s < shards_ && !first; ++s) first = errors_[static_cast<size_t>(s)];
  for (auto& e : errors_) e = nullptr;
  if (first) std::rethrow_exception(first);
}

std::pair<int64_t, int64_t> shard_bounds(int64_t n, int shard, int shards) {
  const int64_t base = n / shards, extra = n % shards;
  const int64_t begin = shard * base + std::min<int64_t>(shard, extra);
  return {begin, begin + base + (shard < extra ? 1 : 0)};
}

namespace {
void link_tensors(const std::vector<torch::Tensor>& master, const std::vector<torch::Tensor>& replica,
                  const char* what) {
  if (master.size() != replica.size())
    throw Error(std::string("a shard replica's ") + what + " do not match the master's");
  for (size_t i = 0; i < master.size(); ++i) {
    torch::Tensor r = replica[i];
    const torch::Tensor& m = master[i];
    // set_data keeps r's autograd identity (its own .grad) and takes m's storage.
    if (r.data_ptr() != m.data_ptr() || r.sizes() != m.sizes()) r.set_data(m.detach());
    if (r.requires_grad() != m.requires_grad()) r.set_requires_grad(m.requires_grad());
  }
}
}  // namespace

void link_replica(const ModuleTensors& master, const ModuleTensors& replica, torch::nn::Module& replica_module,
                  bool training) {
  link_tensors(master.parameters, replica.parameters, "parameters");
  link_tensors(master.buffers, replica.buffers, "buffers");
  if (replica_module.is_training() != training) replica_module.train(training);
}

void write_replica_gradient_sum(const ModuleTensors& master, const std::vector<ModuleTensors>& replicas, size_t i) {
  torch::NoGradGuard no_grad;
  torch::Tensor m = master.parameters.at(i);
  torch::Tensor& target = m.mutable_grad();
  std::vector<torch::Tensor> grads;  // the replicas' gradients, in shard order
  for (const auto& replica : replicas) {
    const torch::Tensor& r = replica.parameters.at(i);
    const torch::Tensor& g = r.grad();
    if (g.defined()) grads.push_back(g);
  }
  if (grads.empty()) {
    if (target.defined()) target.zero_();
    return;
  }
  const auto plain = [&](const torch::Tensor& t) {
    return t.scalar_type() == torch::kFloat32 && t.is_contiguous() && t.sizes() == m.sizes();
  };
  if (!target.defined() || !plain(target)) target = torch::empty_like(m, torch::MemoryFormat::Contiguous);
  // A parameter that is not float (its gradient neither) takes LibTorch's operators.
  if (!plain(target) || !std::all_of(grads.begin(), grads.end(), plain)) {
    target.copy_(grads[0]);
    for (size_t s = 1; s < grads.size(); ++s) target.add_(grads[s]);
    return;
  }
  // The sums as plain loops, the first two shards' in one pass: a reduction runs once per
  // parameter and step, where an operator's fixed cost is most of a small tensor's time.
  float* t = target.data_ptr<float>();
  const int64_t n = target.numel();
  const float* g0 = grads[0].data_ptr<float>();
  if (grads.size() == 1) {
    std::copy(g0, g0 + n, t);
  } else {
    const float* g1 = grads[1].data_ptr<float>();
    for (int64_t k = 0; k < n; ++k) t[k] = g0[k] + g1[k];
  }
  for (size_t s = 2; s < grads.size(); ++s) {
    const float* g = grads[s].data_ptr<float>();
    for (int64_t k = 0; k < n; ++k) t[k] += g[k];
  }
}

void zero_gradients(const std::vector<torch::Tensor>& parameters) {
  torch::NoGradGuard no_grad;
  for (const auto& p : parameters) {
    const torch::Tensor& g = p.grad();
    if (!g.defined()) continue;
    if (g.scalar_type() == torch::kFloat32 && g.is_contiguous()) {
      std::fill(g.data_ptr<float>(), g.data_ptr<float>() + g.numel(), 0.0f);
    } else {
      p.grad().zero_();
    }
  }
}

std::pair<size_t, size_t> reduction_part(const std::vector<int64_t>& sizes, int part, int parts) {
  int64_t total = 0;
  for (int64_t n : sizes) total += n;
  // Parameter i goes to the part its first element's offset falls in.
  const auto part_of = [&](int64_t offset) { return total == 0 ? 0 : static_cast<int>(offset * parts / total); };
  size_t begin = sizes.size(), end = sizes.size();
  int64_t offset = 0;
  for (size_t i = 0; i < sizes.size(); ++i) {
    const int p = part_of(offset);
    if (p == part && begin == sizes.size()) begin = i;
    if (p > part) {
      end = i;
      break;
    }
    offset += sizes[i];
  }
  if (begin == sizes.size()) return {sizes.size(), sizes.size()};
  return {begin, end};
}

}  // namespace pace::nn
