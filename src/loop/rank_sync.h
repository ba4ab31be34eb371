#pragma once
// How the ranks of a multi-process loop share one run folder: rank 0 alone writes, every rank
// agrees with rank 0 on what already exists, and a failure of rank 0's writing is every rank's
// error. With no group (one process) each call is what the loop did before: fs::exists, the
// work itself. Torch-free header.
//
//   RankSync sync(group);                                   // null: one process
//   if (!sync.exists(path)) sync.on_root("writing x", [&] { write_x(path); });
//   // every rank returns here once `path` is written, and may read it
#include <functional>
#include <memory>
#include <string>

namespace pace::dist {
class ProcessGroup;
}

namespace pace::loop {

class RankSync {
 public:
  RankSync() = default;  // one process
  explicit RankSync(std::shared_ptr<dist::ProcessGroup> group) : group_(std::move(group)) {}

  const std::shared_ptr<dist::ProcessGroup>& group() const { return group_; }
  // Whether this process writes the run folder (and draws progress bars): rank 0, or the only one.
  bool writes() const;

  // Whether `path` exists as rank 0 sees it, on every rank (a collective: every rank asks
  // the same questions in the same order). Asked after the ranks meet, so a file rank 0 wrote
  // in the previous step is seen by all; deciding on rank 0 keeps the ranks on one path even
  // where a shared filesystem's caches disagree.
  bool exists(const std::string& path) const;

  // Runs `work` on rank 0 only; every rank returns once it has ended, however long it took.
  // A pace::Error (or other exception) from `work` is thrown on every rank with rank 0's
  // message, so the ranks fail together with the same line. `what` names the step.
  void on_root(const std::string& what, const std::function<void()>& work) const;

  // Returns when every rank got here (no-op in one process); `what` names the step.
  void wait(const std::string& what) const;

  // The ranks must run one job: `mine` (this rank's options as text) equal on every rank, or
  // one pace::Error on every rank naming the first rank that differs and both texts, with
  // `file` as its file. `what` names the options ("loop", "study"). No-op in one process.
  void require_same_options(const std::string& mine, const std::string& what, const std::string& file) const;

 private:
  std::shared_ptr<dist::ProcessGroup> group_;
};

}  // namespace pace::loop
