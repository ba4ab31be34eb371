#include "cli/dist_group.h"

#include "core/log.h"

namespace pace::cli {

std::shared_ptr<dist::ProcessGroup> join_process_group() {
  std::shared_ptr<dist::ProcessGroup> group = dist::ProcessGroup::from_environment();
  // N copies of every info line would bury rank 0's; a rank's own failure still shows.
  if (group && !group->is_root() && log().level() < spdlog::level::warn) log().set_level(spdlog::level::warn);
  return group;
}

}  // namespace pace::cli
