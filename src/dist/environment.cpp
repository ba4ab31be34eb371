#include "dist/environment.h"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <string>

#include "core/error.h"

namespace pace::dist {

namespace {

int64_t parse_integer(const char* name, const char* text, int64_t min, int64_t max) {
  char* end = nullptr;
  errno = 0;
  const long long value = std::strtoll(text, &end, 10);
  if (errno != 0 || end == text || *end != '\0' || value < min || value > max) {
    throw Error(std::string("environment variable ") + name + "='" + text + "' must be an integer in [" +
                    std::to_string(min) + ", " + std::to_string(max) + "]",
                {"", "", name});
  }
  return value;
}

}  // namespace

std::optional<DistEnvironment> read_dist_environment(const EnvLookup& lookup) {
  const EnvLookup get = lookup ? lookup : EnvLookup([](const char* name) { return std::getenv(name); });
  const char* rank = get("RANK");
  const char* world = get("WORLD_SIZE");
  if (rank == nullptr && world == nullptr) return std::nullopt;
  if (world == nullptr)
    throw Error("RANK is set but WORLD_SIZE is not (set both, or neither for one process)", {"", "", "WORLD_SIZE"});
  if (rank == nullptr)
    throw Error("WORLD_SIZE is set but RANK is not (set both, or neither for one process)", {"", "", "RANK"});
  DistEnvironment env;
  env.world_size = static_cast<int>(parse_integer("WORLD_SIZE", world, 1, 1 << 20));
  env.rank = static_cast<int>(parse_integer("RANK", rank, 0, 1 << 20));
  if (env.rank >= env.world_size) {
    throw Error("RANK " + std::to_string(env.rank) + " is not below WORLD_SIZE " + std::to_string(env.world_size),
                {"", "", "RANK"});
  }
  if (const char* local = get("LOCAL_RANK"))
    env.local_rank = static_cast<int>(parse_integer("LOCAL_RANK", local, 0, 1 << 20));
  if (const char* timeout = get("PACE_DIST_TIMEOUT_S")) {
    char* end = nullptr;
    const double value = std::strtod(timeout, &end);
    if (end == timeout || *end != '\0' || !std::isfinite(value) || value <= 0.0) {
      throw Error(std::string("environment variable PACE_DIST_TIMEOUT_S='") + timeout +
                      "' must be a positive number of seconds",
                  {"", "", "PACE_DIST_TIMEOUT_S"});
    }
    env.timeout_s = value;
  }
  if (env.world_size == 1) return std::nullopt;
  const char* addr = get("MASTER_ADDR");
  if (addr == nullptr || *addr == '\0') {
    throw Error("WORLD_SIZE is " + std::to_string(env.world_size) +
                    " but MASTER_ADDR is not set (the host of rank 0, e.g. 127.0.0.1 on one machine)",
                {"", "", "MASTER_ADDR"});
  }
  env.master_addr = addr;
  if (const char* port = get("MASTER_PORT"))
    env.master_port = static_cast<int>(parse_integer("MASTER_PORT", port, 1, 65535));
  const char* trusted = get(kTrustedNetworkVariable);
  if (trusted != nullptr && std::string(trusted) != "0" && std::string(trusted) != "1") {
    throw Error(std::string("environment variable ") + kTrustedNetworkVariable + "='" + trusted + "' must be 0 or 1",
                {"", "", kTrustedNetworkVariable});
  }
  if (!is_loopback_host(env.master_addr) && (trusted == nullptr || std::string(trusted) != "1")) {
    throw Error("MASTER_ADDR=" + env.master_addr +
                    " is not a loopback address: rank 0's rendezvous store and the ranks' connections accept whoever "
                    "reaches them, so a job across machines must run on a network you trust; say so with " +
                    kTrustedNetworkVariable + "=1",
                {"", "", "MASTER_ADDR"});
  }
  return env;
}

bool is_loopback_host(const std::string& host) {
  if (host == "localhost" || host == "::1" || host == "[::1]") return true;
  // 127.a.b.c with a, b, c decimal octets.
  if (host.rfind("127.", 0) != 0) return false;
  int parts = 0;
  size_t i = 0;
  while (i <= host.size()) {
    const size_t dot = std::min(host.find('.', i), host.size());
    const std::string part = host.substr(i, dot - i);
    if (part.empty() || part.size() > 3 || !std::all_of(part.begin(), part.end(), ::isdigit) || std::stoi(part) > 255)
      return false;
    ++parts;
    i = dot + 1;
  }
  return parts == 4;
}

std::pair<int64_t, int64_t> shard_range(int64_t n, int rank, int world_size) {
  const int64_t w = world_size, r = rank;
  const int64_t base = n / w, extra = n % w;
  const int64_t begin = r * base + std::min(r, extra);
  return {begin, begin + base + (r < extra ? 1 : 0)};
}

}  // namespace pace::dist
