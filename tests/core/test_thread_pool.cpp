#include "core/thread_pool.h"

#include <gtest/gtest.h>

#include <atomic>
#include <stdexcept>

namespace pace {
namespace {

TEST(ThreadPool, RunsEveryIndexOnce) {
  ThreadPool pool(2);
  std::vector<std::atomic<int>> hits(100);
  pool.parallel_for(100, [&](size_t i) { hits[i]++; });
  for (auto& h : hits) EXPECT_EQ(h.load(), 1);
}

TEST(ThreadPool, RethrowsTheFirstErrorAfterAllTasksFinish) {
  ThreadPool pool(2);
  std::atomic<int> done{0};
  EXPECT_THROW(pool.parallel_for(20,
                                 [&](size_t i) {
                                   done++;
                                   if (i == 5) throw std::runtime_error("boom");
                                 }),
               std::runtime_error);
  EXPECT_EQ(done.load(), 20);
  // The pool is still usable afterwards.
  std::atomic<int> again{0};
  pool.parallel_for(4, [&](size_t) { again++; });
  EXPECT_EQ(again.load(), 4);
}

}  // namespace
}  // namespace pace
