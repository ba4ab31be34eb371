#include "dist/process_group.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <thread>
#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/torch.h>

#include "core/error.h"
#include "core/log.h"
#include "dist/gloo_group.h"

namespace pace::dist {

namespace {

using Clock = std::chrono::steady_clock;
using Millis = std::chrono::milliseconds;

Millis to_millis(double seconds) { return Millis(static_cast<int64_t>(seconds * 1000.0)); }

std::string first_line(const std::string& text) { return text.substr(0, text.find('\n')); }

std::string seconds_text(double s) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g s", s);
  return buf;
}

std::string join_ranks(const std::vector<int>& ranks) {
  std::string out;
  for (size_t i = 0; i < ranks.size(); ++i) out += (i ? ", " : "") + std::to_string(ranks[i]);
  return out;
}

std::vector<uint8_t> bytes_of(const std::string& s) { return std::vector<uint8_t>(s.begin(), s.end()); }
std::string string_of(const std::vector<uint8_t>& b) { return std::string(b.begin(), b.end()); }

// How long a survivor waits for the other survivors to check in after a collective failed:
// the ranks that never do are the ones named. Taken out of the timeout, so that the whole
// failure still ends within it.
double grace_s(double timeout_s) { return std::min(5.0, timeout_s / 4.0); }

bool is_loopback(const std::string& host) { return host == "localhost" || host.rfind("127.", 0) == 0 || host == "::1"; }

// TCPStore's own bind failure is a c10 error with a backtrace; this asks the kernel first, so
// that a port in use is one line that says so.
void check_port_free(int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return;
  const int one = 1;
  ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_ANY);
  addr.sin_port = htons(static_cast<uint16_t>(port));
  const bool in_use = ::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 && errno == EADDRINUSE;
  ::close(fd);
  if (in_use) {
    throw Error("MASTER_PORT " + std::to_string(port) +
                " is already in use on this machine (another job or a stale process?): choose another port");
  }
}

// The error of a survivor whose store calls failed: rank 0 hosts the store.
Error rendezvous_lost(const DistEnvironment& env, const std::string& what) {
  return Error("rank 0 (host of the rendezvous at " + env.master_addr + ":" + std::to_string(env.master_port) +
               ") stopped answering during " + what + " (it died or hung); rank " + std::to_string(env.rank) +
               " gives up");
}

}  // namespace

ProcessGroup::Impl::~Impl() {
  if (heartbeat_thread.joinable()) {
    {
      std::lock_guard<std::mutex> lock(heartbeat->mutex);
      heartbeat->stop = true;
    }
    heartbeat->wake.notify_all();
    // A broken group's store may be a dead rank 0's: the thread's last post could block for
    // the store's timeout, so it is left to end with the process.
    if (broken) {
      heartbeat_thread.detach();
    } else {
      heartbeat_thread.join();
    }
  }
  // After a failed collective Gloo's threads may still wait on the dead peer's socket, and
  // joining them would turn the clear error into a hang at exit: a broken group is left to
  // the operating system instead of being torn down.
  if (broken) {
    (void)gloo.release();
    (void)store.release();
  }
}

// The ranks other than this one that do not check in under `name` within the grace time.
// Throws (naming rank 0) when the store itself is gone: rank 0 hosts it.
std::vector<int> ProcessGroup::Impl::silent_ranks(const std::string& name) {
  store->set(key(name + "/" + std::to_string(env.rank)), bytes_of("1"));
  const auto deadline = Clock::now() + to_millis(grace_s(env.timeout_s));
  std::vector<int> missing;
  while (true) {
    missing.clear();
    for (int r = 0; r < env.world_size; ++r) {
      if (r != env.rank && !store->check({key(name + "/" + std::to_string(r))})) missing.push_back(r);
    }
    if (missing.empty() || Clock::now() >= deadline) return missing;
    std::this_thread::sleep_for(Millis(50));
  }
}

// The error every survivor of a failed collective throws: which ranks went silent.
Error ProcessGroup::Impl::failure(const std::string& what, const std::string& cause) {
  broken = true;
  std::vector<int> silent;
  try {
    silent = silent_ranks("alive");
  } catch (const std::exception&) {
    return rendezvous_lost(env, what);
  }
  if (silent.empty()) {
    return Error(what + " failed on rank " + std::to_string(env.rank) + ": " + first_line(cause));
  }
  return Error(std::string(silent.size() == 1 ? "rank " : "ranks ") + join_ranks(silent) +
               " stopped answering during " + what + " (died or hung; waited up to " + seconds_text(env.timeout_s) +
               "); rank " + std::to_string(env.rank) + " gives up");
}

void ProcessGroup::Impl::open_store() {
  c10d::TCPStoreOptions options;
  options.port = static_cast<uint16_t>(env.master_port);
  options.isServer = env.rank == 0;
  options.waitWorkers = false;  // the join below waits, and names who is missing
  options.timeout = to_millis(env.timeout_s);
  if (env.rank == 0) check_port_free(env.master_port);
  try {
    store = c10::make_intrusive<c10d::TCPStore>(env.master_addr, options);
  } catch (const std::exception& e) {
    if (env.rank == 0) {
      throw Error("rank 0 could not open the rendezvous on port " + std::to_string(env.master_port) + ": " +
                  first_line(e.what()));
    }
    throw Error("rank " + std::to_string(env.rank) + " could not reach rank 0's rendezvous at " + env.master_addr +
                ":" + std::to_string(env.master_port) + " within " + seconds_text(env.timeout_s) +
                " (is rank 0 running, with the same MASTER_ADDR and MASTER_PORT?)");
  }
}

// Every rank posts its WORLD_SIZE; rank 0 checks that all ranks came and agree, then posts
// "ready" or the reason to abort, which the others wait for.
void ProcessGroup::Impl::join() {
  store->set(key("join/" + std::to_string(env.rank)), bytes_of(std::to_string(env.world_size)));
  const auto deadline = Clock::now() + to_millis(env.timeout_s);
  if (env.rank == 0) {
    // A rank that came with another WORLD_SIZE is reported at once, not after the timeout.
    std::vector<int> missing;
    std::string reason;
    while (reason.empty()) {
      missing.clear();
      for (int r = 1; r < env.world_size && reason.empty(); ++r) {
        const std::string k = key("join/" + std::to_string(r));
        if (!store->check({k})) {
          missing.push_back(r);
          continue;
        }
        const std::string theirs = string_of(store->get(k));
        if (theirs != std::to_string(env.world_size)) {
          reason = "WORLD_SIZE differs between ranks: rank 0 has " + std::to_string(env.world_size) + ", rank " +
                   std::to_string(r) + " has " + theirs;
        }
      }
      if (!reason.empty() || missing.empty()) break;
      if (Clock::now() >= deadline) {
        reason = std::string(missing.size() == 1 ? "rank " : "ranks ") + join_ranks(missing) + " did not join within " +
                 seconds_text(env.timeout_s) + " (WORLD_SIZE is " + std::to_string(env.world_size) + ")";
        break;
      }
      std::this_thread::sleep_for(Millis(50));
    }
    if (!reason.empty()) {
      store->set(key("abort"), bytes_of(reason));
      // The others read the reason from rank 0's store; leave them a moment to do so.
      std::this_thread::sleep_for(Millis(500));
      throw Error(reason);
    }
    store->set(key("ready"), bytes_of("1"));
    return;
  }
  try {
    while (true) {
      if (store->check({key("abort")})) throw Error(string_of(store->get(key("abort"))));
      if (store->check({key("ready")})) return;
      if (Clock::now() >= deadline) break;
      std::this_thread::sleep_for(Millis(50));
    }
  } catch (const Error&) {
    throw;
  } catch (const std::exception&) {
    // Rank 0's store closed: it gave up (it has said why) or died.
  }
  throw Error("rank 0 did not confirm that all " + std::to_string(env.world_size) + " ranks joined within " +
              seconds_text(env.timeout_s) + " (see rank 0's message; is WORLD_SIZE the same on every rank?)");
}

void ProcessGroup::Impl::open_gloo() {
  auto options = c10d::ProcessGroupGloo::Options::create(to_millis(env.timeout_s - grace_s(env.timeout_s)));
  // GLOO_SOCKET_IFNAME is PyTorch's variable for the interface on multi-homed nodes; on
  // one machine the loopback; otherwise the address the host name resolves to.
  if (const char* ifname = std::getenv("GLOO_SOCKET_IFNAME")) {
    options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(ifname));
  } else if (is_loopback(env.master_addr)) {
    options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
  } else {
    options->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
  }
  try {
    auto prefixed = c10::make_intrusive<c10d::PrefixStore>("gloo", store);
    gloo = c10::make_intrusive<c10d::ProcessGroupGloo>(prefixed, env.rank, env.world_size, options);
  } catch (const std::exception& e) {
    throw failure("connecting the ranks", e.what());
  }
}

// Every heartbeat_period_s the counter heartbeat/<rank> goes up by one. The period is a tenth
// of the timeout (at most 1 s), so a rank alive but busy is never mistaken for a dead one.
void ProcessGroup::Impl::start_heartbeat() {
  heartbeat = std::make_shared<Heartbeat>();
  const Millis period = to_millis(std::clamp(env.timeout_s / 10.0, 0.01, 1.0));
  heartbeat_thread = std::thread([state = heartbeat, store = store, name = heartbeat_key(env.rank), period] {
    try {
      std::unique_lock<std::mutex> lock(state->mutex);
      while (!state->stop) {
        lock.unlock();
        store->add(name, 1);
        lock.lock();
        state->wake.wait_for(lock, period, [&] { return state->stop; });
      }
    } catch (const std::exception&) {
      // The store is gone (rank 0 ended): the waits of this rank report that themselves.
    }
  });
}

std::shared_ptr<ProcessGroup> ProcessGroup::connect(const DistEnvironment& env) {
  // Gloo writes to its peers' sockets without MSG_NOSIGNAL: a write to a rank that died would
  // end this one by SIGPIPE, silently, instead of the error that names the dead rank (Python,
  // which PyTorch's own launcher runs under, ignores SIGPIPE for the same reason).
  ::signal(SIGPIPE, SIG_IGN);
  auto impl = std::make_shared<Impl>();
  impl->env = env;
  impl->open_store();
  impl->join();
  impl->open_gloo();
  impl->start_heartbeat();
  if (env.rank == 0) {
    log().info("data-parallel: {} ranks, rendezvous at {}:{}, timeout {}", env.world_size, env.master_addr,
               env.master_port, seconds_text(env.timeout_s));
  }
  return std::shared_ptr<ProcessGroup>(new ProcessGroup(impl));
}

std::shared_ptr<ProcessGroup> ProcessGroup::from_environment() {
  const std::optional<DistEnvironment> env = read_dist_environment();
  if (!env) return nullptr;
  return connect(*env);
}

int ProcessGroup::rank() const { return impl_->env.rank; }
int ProcessGroup::world_size() const { return impl_->env.world_size; }
double ProcessGroup::timeout_s() const { return impl_->env.timeout_s; }

void ProcessGroup::barrier(const std::string& what) {
  impl_->run(what, [&] { return impl_->gloo->barrier(); });
}

void ProcessGroup::wait_for_all(const std::string& what) {
  Impl& im = *impl_;
  const DistEnvironment& env = im.env;
  const std::string base = "wait/" + std::to_string(im.waits++) + "/";
  const Millis timeout = to_millis(env.timeout_s);
  // Returns once every rank has posted base + phase + <rank>; a rank whose heartbeat stands
  // still for the timeout meanwhile is the error.
  auto await_all = [&](const std::string& phase) {
    std::vector<int64_t> beats(static_cast<size_t>(env.world_size), -1);
    std::vector<Clock::time_point> alive_at(static_cast<size_t>(env.world_size), Clock::now());
    const auto start = Clock::now();
    while (true) {
      std::vector<int> missing, silent;
      for (int r = 0; r < env.world_size; ++r) {
        if (r != env.rank && !im.store->check({im.key(base + phase + std::to_string(r))})) missing.push_back(r);
      }
      if (missing.empty()) return;
      const auto now = Clock::now();
      for (int r : missing) {
        const int64_t beat = im.store->add(im.heartbeat_key(r), 0);
        if (beat != beats[static_cast<size_t>(r)]) {
          beats[static_cast<size_t>(r)] = beat;
          alive_at[static_cast<size_t>(r)] = now;
        }
        if (now - alive_at[static_cast<size_t>(r)] > timeout) silent.push_back(r);
      }
      if (!silent.empty()) {
        throw Error(std::string(silent.size() == 1 ? "rank " : "ranks ") + join_ranks(silent) +
                    " stopped answering during " + what + " (died or hung: no sign of life for " +
                    seconds_text(env.timeout_s) + "); rank " + std::to_string(env.rank) + " gives up");
      }
      // Quick polls for ranks that arrive together, slower ones for a long wait.
      std::this_thread::sleep_for(now - start < std::chrono::seconds(1) ? Millis(5) : Millis(50));
    }
  };
  try {
    im.store->set(im.key(base + "in/" + std::to_string(env.rank)), bytes_of(what));
    await_all("in/");
    // Every rank makes the same waits in the same order; one that waits for another step has
    // left the common path (a bug, not a fault of the machine): said, rather than a silent mismatch.
    for (int r = 0; r < env.world_size; ++r) {
      if (r == env.rank) continue;
      const std::string theirs = string_of(im.store->get(im.key(base + "in/" + std::to_string(r))));
      if (theirs != what) {
        throw Error("the ranks left the common path: rank " + std::to_string(env.rank) + " waits for " + what +
                    ", rank " + std::to_string(r) + " for " + theirs);
      }
    }
    // Rank 0 hosts the store, so it leaves last: a rank still polling must not find it gone.
    im.store->set(im.key(base + "out/" + std::to_string(env.rank)), bytes_of("1"));
    if (env.rank == 0) await_all("out/");
  } catch (const Error&) {
    im.broken = true;
    throw;
  } catch (const std::exception&) {
    im.broken = true;
    throw rendezvous_lost(env, what);
  }
}

std::vector<double> ProcessGroup::all_reduce_sum(const std::vector<double>& values, const std::string& what) {
  std::vector<at::Tensor> tensors{torch::tensor(values, torch::kFloat64)};
  impl_->run(what, [&] { return impl_->gloo->allreduce(tensors); });
  const at::Tensor& t = tensors.front();
  return std::vector<double>(t.data_ptr<double>(), t.data_ptr<double>() + t.numel());
}

void ProcessGroup::broadcast_bytes(std::string& data, int root, const std::string& what) {
  c10d::BroadcastOptions options;
  options.rootRank = root;
  std::vector<at::Tensor> size{torch::tensor({static_cast<int64_t>(data.size())}, torch::kInt64)};
  impl_->run(what, [&] { return impl_->gloo->broadcast(size, options); });
  const int64_t n = size.front().item<int64_t>();
  std::vector<at::Tensor> bytes{torch::empty({n}, torch::kUInt8)};
  if (rank() == root) std::copy(data.begin(), data.end(), bytes.front().data_ptr<uint8_t>());
  if (n > 0) impl_->run(what, [&] { return impl_->gloo->broadcast(bytes, options); });
  if (rank() != root) data.assign(bytes.front().data_ptr<uint8_t>(), bytes.front().data_ptr<uint8_t>() + n);
}

std::vector<std::string> ProcessGroup::all_gather_bytes(const std::string& data, const std::string& what) {
  // One broadcast per rank: meant for small records (results, summaries), not for tensors.
  std::vector<std::string> all(static_cast<size_t>(world_size()));
  for (int r = 0; r < world_size(); ++r) {
    if (r == rank()) all[static_cast<size_t>(r)] = data;
    broadcast_bytes(all[static_cast<size_t>(r)], r, what);
  }
  return all;
}

}  // namespace pace::dist
