#pragma once
// A data-parallel process group on PyTorch's c10d: a TCPStore rendezvous at
// MASTER_ADDR:MASTER_PORT (hosted by rank 0) and a ProcessGroupGloo over TCP, the engine under
// PyTorch DDP on CPUs. Torch-free header (the group lives behind a pointer): the CLI and the
// loop hold one and pass it down; the tensor collectives are in dist/tensor_collectives.h.
//
//   std::shared_ptr<ProcessGroup> group = ProcessGroup::from_environment();  // null: one process
//   if (group) group->barrier("collect");
//
// Failure is one pace::Error on every surviving rank, never a hang: a rank that does not join
// within the timeout, a WORLD_SIZE that differs between ranks, a port already in use, or a rank
// that dies or stops answering in a collective (its number is in the message).
#include <memory>
#include <string>
#include <vector>

#include "dist/environment.h"

namespace pace::dist {

class ProcessGroup {
 public:
  // Joins the group `env` describes (blocks until every rank has joined, or throws).
  static std::shared_ptr<ProcessGroup> connect(const DistEnvironment& env);
  // The group the environment describes, or null when it describes none (one process).
  static std::shared_ptr<ProcessGroup> from_environment();

  int rank() const;
  int world_size() const;
  bool is_root() const { return rank() == 0; }
  double timeout_s() const;

  // Returns when every rank has called it; `what` names the step in a failure's message.
  // Waits at most the timeout: for ranks that reach it together (steps of training).
  void barrier(const std::string& what);
  // Returns when every rank has called it, however long the slowest rank takes: the barrier
  // after work that ranks share unevenly (rank 0 writing a file the others then read, a
  // shard of rollouts larger than another). A rank is given up on only when it stops showing
  // signs of life (every rank's heartbeat thread posts to the rendezvous store, so a rank busy
  // computing still does; a dead or stopped one does not) for the timeout; the error names it.
  void wait_for_all(const std::string& what);
  // Element-wise sums of `values` over ranks (every rank passes the same length).
  std::vector<double> all_reduce_sum(const std::vector<double>& values, const std::string& what);
  // Rank `root`'s bytes on every rank (the others' `data` is replaced).
  void broadcast_bytes(std::string& data, int root, const std::string& what);
  // Every rank's `data`, indexed by rank, on every rank.
  std::vector<std::string> all_gather_bytes(const std::string& data, const std::string& what);

  struct Impl;
  Impl& impl() { return *impl_; }

 private:
  explicit ProcessGroup(std::shared_ptr<Impl> impl) : impl_(std::move(impl)) {}
  std::shared_ptr<Impl> impl_;
};

}  // namespace pace::dist
