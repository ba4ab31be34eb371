#pragma once
// Inside of dist::ProcessGroup: the c10d objects, for this layer's .cpp files only.
//
// ProcessGroupGloo.hpp declares its class only under USE_C10D_GLOO (the macro LibTorch's own
// build defines); Debian's libtorch_cpu.so exports the Gloo backend, so defining it here is
// all that the header needs. Defined here rather than on the target so that the precompiled
// <torch/torch.h> of pace_learning stays valid.
#ifndef USE_C10D_GLOO
#define USE_C10D_GLOO 1
#endif
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#include <vector>

#include "core/error.h"
#include "dist/process_group.h"

namespace pace::dist {

struct ProcessGroup::Impl {
  DistEnvironment env;
  c10::intrusive_ptr<c10d::TCPStore> store;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> gloo;
  bool broken = false;  // a collective failed: see the destructor
  int64_t waits = 0;    // wait_for_all calls so far: every rank makes them in the same order

  // The heartbeat: a thread that bumps this rank's counter in the store, so that a rank busy
  // outside any collective is told apart from a dead one (wait_for_all). The thread holds its
  // own reference to the store and to this state, so it may outlive a broken group.
  struct Heartbeat {
    std::mutex mutex;
    std::condition_variable wake;
    bool stop = false;
  };
  std::shared_ptr<Heartbeat> heartbeat;
  std::thread heartbeat_thread;

  ~Impl();
  std::string key(const std::string& name) const { return "pace/" + name; }
  void open_store();
  void join();
  void open_gloo();
  void start_heartbeat();
  std::string heartbeat_key(int rank) const { return key("heartbeat/" + std::to_string(rank)); }
  // The ranks other than this one that do not check in under `name` within the grace time.
  std::vector<int> silent_ranks(const std::string& name);
  // The error every survivor of a failed collective throws: which ranks went silent.
  Error failure(const std::string& what, const std::string& cause);

  // Runs one collective to its end; any failure becomes failure(what, ...).
  template <class MakeWork>
  void run(const std::string& what, MakeWork make_work) {
    try {
      c10::intrusive_ptr<c10d::Work> work = make_work();
      work->wait(std::chrono::milliseconds(static_cast<int64_t>(env.timeout_s * 1000.0)));
    } catch (const Error&) {
      throw;
    } catch (const std::exception& e) {
      throw failure(what, e.what());
    }
  }
};

}  // namespace pace::dist
