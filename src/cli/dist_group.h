#pragma once
// The data-parallel group a command joins when it was started as one of N processes
// (`pace launch`, torchrun-style variables, Slurm): one place, so every data-parallel verb
// behaves the same.
#include <memory>

#include "dist/process_group.h"

namespace pace::cli {

// Joins the group the environment describes; null when it describes none (one process, as
// without this layer). Ranks other than 0 log warnings and errors only: rank 0 speaks for all.
std::shared_ptr<dist::ProcessGroup> join_process_group();

// Whether this process draws progress bars and prints results: rank 0, or the only process.
inline bool speaks(const std::shared_ptr<dist::ProcessGroup>& group) { return !group || group->is_root(); }

}  // namespace pace::cli
