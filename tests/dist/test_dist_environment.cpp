// The torchrun convention read from the environment: what counts as one process, what is a
// clear error, and how a batch is split over ranks.
#include <gtest/gtest.h>

#include <map>
#include <string>

#include "core/error.h"
#include "dist/environment.h"

namespace pace::dist {
namespace {

EnvLookup env_of(const std::map<std::string, std::string>& vars) {
  return [vars](const char* name) -> const char* {
    auto it = vars.find(name);
    return it == vars.end() ? nullptr : it->second.c_str();
  };
}

std::string error_of(const std::map<std::string, std::string>& vars) {
  try {
    read_dist_environment(env_of(vars));
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(DistEnvironment, NoVariablesIsOneProcess) {
  EXPECT_FALSE(read_dist_environment(env_of({})).has_value());
  // MASTER_* alone (left over in a shell) do not make a job.
  EXPECT_FALSE(read_dist_environment(env_of({{"MASTER_ADDR", "10.0.0.1"}, {"MASTER_PORT", "1234"}})).has_value());
  EXPECT_FALSE(read_dist_environment(env_of({{"RANK", "0"}, {"WORLD_SIZE", "1"}})).has_value());
}

TEST(DistEnvironment, ReadsTheTorchrunVariables) {
  auto env = read_dist_environment(env_of({{"RANK", "1"},
                                           {"WORLD_SIZE", "4"},
                                           {"LOCAL_RANK", "1"},
                                           {"MASTER_ADDR", "node7"},
                                           {"MASTER_PORT", "29600"},
                                           {"PACE_DIST_TRUSTED_NETWORK", "1"},
                                           {"PACE_DIST_TIMEOUT_S", "12.5"}}));
  ASSERT_TRUE(env.has_value());
  EXPECT_EQ(env->rank, 1);
  EXPECT_EQ(env->world_size, 4);
  EXPECT_EQ(env->local_rank, 1);
  EXPECT_EQ(env->master_addr, "node7");
  EXPECT_EQ(env->master_port, 29600);
  EXPECT_DOUBLE_EQ(env->timeout_s, 12.5);
  auto defaults = read_dist_environment(env_of({{"RANK", "0"}, {"WORLD_SIZE", "2"}, {"MASTER_ADDR", "127.0.0.1"}}));
  ASSERT_TRUE(defaults.has_value());
  EXPECT_EQ(defaults->master_port, kDefaultMasterPort);
  EXPECT_DOUBLE_EQ(defaults->timeout_s, kDefaultTimeoutS);
}

TEST(DistEnvironment, BadVariablesNameThemselves) {
  EXPECT_NE(error_of({{"RANK", "0"}, {"WORLD_SIZE", "2"}}).find("MASTER_ADDR"), std::string::npos);
  EXPECT_NE(error_of({{"RANK", "0"}}).find("WORLD_SIZE"), std::string::npos);
  EXPECT_NE(error_of({{"WORLD_SIZE", "2"}}).find("RANK"), std::string::npos);
  EXPECT_NE(error_of({{"RANK", "2"}, {"WORLD_SIZE", "2"}, {"MASTER_ADDR", "h"}}).find("not below WORLD_SIZE"),
            std::string::npos);
  EXPECT_NE(error_of({{"RANK", "x"}, {"WORLD_SIZE", "2"}, {"MASTER_ADDR", "h"}}).find("RANK='x'"), std::string::npos);
  EXPECT_NE(error_of({{"RANK", "0"}, {"WORLD_SIZE", "0"}, {"MASTER_ADDR", "h"}}).find("WORLD_SIZE"), std::string::npos);
  EXPECT_NE(error_of({{"RANK", "0"}, {"WORLD_SIZE", "2"}, {"MASTER_ADDR", "h"}, {"MASTER_PORT", "70000"}})
                .find("MASTER_PORT"),
            std::string::npos);
  EXPECT_NE(error_of({{"RANK", "0"}, {"WORLD_SIZE", "2"}, {"MASTER_ADDR", "h"}, {"PACE_DIST_TIMEOUT_S", "-1"}})
                .find("PACE_DIST_TIMEOUT_S"),
            std::string::npos);
}

TEST(DistEnvironment, AnAddressBeyondLoopbackNeedsATrustedNetwork) {
  const std::map<std::string, std::string> job{{"RANK", "1"}, {"WORLD_SIZE", "2"}, {"MASTER_PORT", "29600"}};
  auto with = [&](std::map<std::string, std::string> extra) {
    extra.insert(job.begin(), job.end());
    return extra;
  };
  for (const char* local : {"127.0.0.1", "127.1.2.3", "localhost", "::1"}) {
    auto env = read_dist_environment(env_of(with({{"MASTER_ADDR", local}})));
    ASSERT_TRUE(env.has_value()) << local;
    EXPECT_EQ(env->master_addr, local);
  }
  for (const char* remote : {"node7", "10.0.0.1", "0.0.0.0", "127.0.0.1.evil.example", "127.0.0.256", "127.0.0"}) {
    EXPECT_EQ(error_of(with({{"MASTER_ADDR", remote}})),
              std::string("MASTER_ADDR: MASTER_ADDR=") + remote +
                  " is not a loopback address: rank 0's rendezvous store and the ranks' connections accept whoever "
                  "reaches them, so a job across machines must run on a network you trust; say so with "
                  "PACE_DIST_TRUSTED_NETWORK=1")
        << remote;
    EXPECT_NE(error_of(with({{"MASTER_ADDR", remote}, {"PACE_DIST_TRUSTED_NETWORK", "0"}})).find("trust"),
              std::string::npos);
    auto trusted = read_dist_environment(env_of(with({{"MASTER_ADDR", remote}, {"PACE_DIST_TRUSTED_NETWORK", "1"}})));
    ASSERT_TRUE(trusted.has_value()) << remote;
    EXPECT_EQ(trusted->master_addr, remote);
  }
  EXPECT_NE(error_of(with({{"MASTER_ADDR", "node7"}, {"PACE_DIST_TRUSTED_NETWORK", "yes"}}))
                .find("PACE_DIST_TRUSTED_NETWORK='yes' must be 0 or 1"),
            std::string::npos);
}

TEST(DistEnvironment, ShardsTileTheBatchInRankOrder) {
  for (int64_t n : {0, 1, 5, 16, 17}) {
    for (int world : {1, 2, 3, 7}) {
      int64_t next = 0, smallest = n, largest = 0;
      for (int r = 0; r < world; ++r) {
        const auto [begin, end] = shard_range(n, r, world);
        EXPECT_EQ(begin, next) << n << " over " << world;
        EXPECT_LE(begin, end);
        smallest = std::min(smallest, end - begin);
        largest = std::max(largest, end - begin);
        next = end;
      }
      EXPECT_EQ(next, n);
      EXPECT_LE(largest - smallest, 1);  // balanced
    }
  }
}

}  // namespace
}  // namespace pace::dist
