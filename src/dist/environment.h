#pragma once
// Where this process sits in a data-parallel job, read from the variables torchrun and Slurm
// users already set: RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT, plus
// PACE_DIST_TIMEOUT_S (how long a collective waits for a silent rank, default 60 s) and
// PACE_DIST_TRUSTED_NETWORK=1 (see below). Torch-free, so the CLI and `pace launch` read it without LibTorch.
//
//   std::optional<DistEnvironment> env = read_dist_environment();   // nullopt: one process
//   auto [begin, end] = shard_range(batch, env->rank, env->world_size);
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <utility>

namespace pace::dist {

inline constexpr double kDefaultTimeoutS = 60.0;
inline constexpr int kDefaultMasterPort = 29500;  // torchrun's default
// The variable by which a user says that the network between the machines of a job is
// trusted: the rendezvous store and the ranks' connections authenticate no one.
inline constexpr const char* kTrustedNetworkVariable = "PACE_DIST_TRUSTED_NETWORK";

struct DistEnvironment {
  int rank = 0;
  int world_size = 1;
  int local_rank = 0;
  std::string master_addr;
  int master_port = kDefaultMasterPort;
  double timeout_s = kDefaultTimeoutS;
};

// Reads a variable; the default is std::getenv. Tests pass their own.
using EnvLookup = std::function<const char*(const char*)>;

// nullopt when neither RANK nor WORLD_SIZE is set (one process, as without this layer), and
// also for WORLD_SIZE=1 with RANK 0 (a one-process job needs no group). A job that sets one of
// them must set both and MASTER_ADDR; a bad value is one pace::Error naming the variable. A
// MASTER_ADDR that is not loopback (a job across machines) is refused unless
// PACE_DIST_TRUSTED_NETWORK=1: whoever reaches rank 0's store can join or disturb the job.
std::optional<DistEnvironment> read_dist_environment(const EnvLookup& lookup = {});

// 127.0.0.0/8, ::1 or localhost, as written (no name is resolved).
bool is_loopback_host(const std::string& host);

// The contiguous part [begin, end) of n items that `rank` of `world_size` takes: the first
// n % world_size ranks take one more, so the parts concatenated in rank order are 0 .. n-1.
std::pair<int64_t, int64_t> shard_range(int64_t n, int rank, int world_size);

}  // namespace pace::dist
