// Offscreen rendering on OSMesa: images have the asked size and show the scene.
#include <gtest/gtest.h>

#include <cstdlib>

#include "core/error.h"
#include "sim/env.h"
#include "sim/tasks/tasks.h"

namespace pace::sim {
namespace {

TEST(SimRender, ObservationImagesAtTheAskedSize) {
  EnvOptions options;
  options.agentview_rgb = true;
  options.eye_in_hand_rgb = true;
  options.image_size = 32;
  Env env(make_task(0), 0, options);
  const Observation& o = env.observation();
  ASSERT_EQ(o.agentview_rgb.size(), 32u * 32u * 3u);
  ASSERT_EQ(o.eye_in_hand_rgb.size(), 32u * 32u * 3u);
  EXPECT_EQ(o.image_size, 32);
  // Not a blank picture: some variation between pixels.
  uint8_t lo = 255, hi = 0;
  for (uint8_t v : o.agentview_rgb) lo = std::min(lo, v), hi = std::max(hi, v);
  EXPECT_GT(hi - lo, 40);
}

TEST(SimRender, SameStateSamePixels) {
  Env env(make_task(3), 3);
  std::vector<uint8_t> a, b, big;
  env.render("agentview", 64, a);
  env.render("agentview", 64, b);
  EXPECT_EQ(a, b);
  env.render("agentview", 128, big);
  EXPECT_EQ(big.size(), 128u * 128u * 3u);
  EXPECT_THROW(env.render("no_camera", 64, a), Error);
  EXPECT_THROW(env.render("agentview", kMaxRenderSize + 1, a), Error);
}

// Read before main(), i.e. before any renderer existed: whether the user chose llvmpipe's threads.
const bool kUserSetLpThreads = std::getenv("LP_NUM_THREADS") != nullptr;

TEST(SimRender, OneSamplePerPixelRasterisedInTheCallingThread) {
  // The two settings that made a 64x64 render 5x cheaper (src/sim/scene.cpp, renderer.cpp):
  // no multisampled framebuffer, and llvmpipe without its thread pool unless the user set
  // LP_NUM_THREADS.
  Env env(make_task(0), 0);
  EXPECT_EQ(env.model()->vis.quality.offsamples, 0);
  std::vector<uint8_t> rgb;
  env.render("agentview", 64, rgb);
  if (kUserSetLpThreads) GTEST_SKIP() << "LP_NUM_THREADS was set by the user; the renderer keeps it";
  const char* lp = std::getenv("LP_NUM_THREADS");
  ASSERT_NE(lp, nullptr);
  EXPECT_STREQ(lp, "0");
}

TEST(SimRender, FigureSizedPicturesUpTo512) {
  // `pace sim render --size 512`: a bigger buffer is made on demand, and a small picture
  // after it is the same as before it.
  Env env(make_task(0), 0);
  std::vector<uint8_t> small, large, small_again;
  env.render("agentview", 64, small);
  env.render("agentview", kMaxRenderSize, large);
  ASSERT_EQ(large.size(), static_cast<size_t>(kMaxRenderSize) * kMaxRenderSize * 3);
  uint8_t lo = 255, hi = 0;
  for (uint8_t v : large) lo = std::min(lo, v), hi = std::max(hi, v);
  EXPECT_GT(hi - lo, 40);
  env.render("agentview", 64, small_again);
  EXPECT_EQ(small, small_again);
}

TEST(SimRender, ImageSizeOutOfRangeIsAnError) {
  EnvOptions options;
  options.image_size = 512;
  EXPECT_THROW(Env(make_task(0), 0, options), Error);
}

}  // namespace
}  // namespace pace::sim
