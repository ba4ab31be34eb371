// `pace data annotate --serve` in a real browser: headless Chromium loads the page, a person's
// clicks and key presses mark two boundaries on a stored episode, save, and write the store;
// the saved file and the store are then read back. First a page of another local origin, open
// in the same browser, tries to save and to stop the server, and is refused. Skipped where
// Chromium is not installed.
// PACE_ANNOTATE_SCREENSHOT=path.png also keeps a screenshot of the page (README's).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "core/atomic_file.h"
#include "data/episode_store.h"
#include "data/validation.h"
#include "support/browser.h"
#include "support/local_http.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
using testing_support::ChildProcess;
using testing_support::HeadlessBrowser;

// Frames that look like something: a bright square moving across a dark table.
Episode camera_episode(int64_t T, int64_t seed, bool success) {
  Episode e = testing_support::make_episode(T, seed, success, /*image_size=*/32);
  e.phase.assign(static_cast<size_t>(T), -1);
  e.progress.assign(static_cast<size_t>(T), std::nanf(""));
  e.progress_external.clear();
  e.info.num_phases = 0;
  NdArray<uint8_t>& images = e.image_obs.at(kObsAgentviewRgb);
  for (int64_t t = 0; t < T; ++t) {
    for (int64_t y = 0; y < 32; ++y) {
      for (int64_t x = 0; x < 32; ++x) {
        const bool block = std::abs(x - (4 + 24 * t / T)) < 4 && std::abs(y - 16) < 4;
        const size_t i = static_cast<size_t>(((t * 32 + y) * 32 + x) * 3);
        images.values[i] = block ? 220 : 60;
        images.values[i + 1] = block ? 40 : 70;
        images.values[i + 2] = block ? 40 : 90;
      }
    }
  }
  return e;
}

TEST(AnnotateBrowser, MarkTwoBoundariesSaveAndWriteTheStore) {
  const std::string chromium = testing_support::find_chromium();
  if (chromium.empty()) {
    GTEST_SKIP() << "Chromium is not installed (apt-get install chromium-headless-shell, or set PACE_CHROMIUM): "
                    "the annotation page is not tested in a browser";
  }
  const fs::path dir = testing_support::scratch_dir("annotate_browser");
  const std::string store = (dir / "store.h5").string();
  const std::string boundaries = (dir / "boundaries.csv").string();
  const std::string annotated = (dir / "annotated.h5").string();
  {
    EpisodeWriter w = EpisodeWriter::create(store);
    w.add(camera_episode(24, 1, true));
    w.add(camera_episode(30, 2, true));
    w.commit();
  }
  ChildProcess server = ChildProcess::start({PACE_BINARY, "data", "annotate", store, "--serve", "--port", "0",
                                             "--boundaries", boundaries, "--out", annotated});
  const std::string banner = server.read_line(30.0);
  const testing_support::ServedAddress address = testing_support::served_address(banner);
  ASSERT_GT(address.port, 0) << "server printed: " << banner;
  ASSERT_FALSE(address.token.empty()) << "server printed: " << banner;
  const std::string url = address.url;
  const std::string store_before = read_text_file(store);

  // Another page on this machine (another port is another origin) that posts to the server:
  // the attack of a text/plain POST, which needs no CORS preflight, with the token and
  // without it; the page's own kind of request, whose preflight is refused; and Quit.
  std::string hostile = R"(<!DOCTYPE html><html><body><script>
const body = JSON.stringify({episodes: [{episode: "demo_0", first_frames: [0, 3]}], write_store: true});
const simple = (path) => fetch("TARGET" + path, {method: "POST", mode: "no-cors",
                                                 headers: {"Content-Type": "text/plain"}, body: body});
Promise.allSettled([
  simple("/api/save"),
  simple("/api/save?token=TOKEN"),
  fetch("TARGET/api/save", {method: "POST", headers: {"Content-Type": "application/json", "X-Pace-Token": "TOKEN"},
                            body: body}),
  simple("/api/quit?token=TOKEN"),
]).then((r) => { document.body.dataset.done = r.map((x) => x.status).join(","); });
</script></body></html>)";
  for (const auto& [name, value] :
       {std::pair<std::string, std::string>{"TARGET", "http://127.0.0.1:" + std::to_string(address.port)},
        {"TOKEN", address.token}}) {
    for (auto at = hostile.find(name); at != std::string::npos; at = hostile.find(name)) {
      hostile.replace(at, name.size(), value);
    }
  }
  testing_support::OnePageServer other(hostile);

  {
    HeadlessBrowser browser(chromium, dir / "profile");
    browser.open("http://127.0.0.1:" + std::to_string(other.port()) + "/");
    ASSERT_TRUE(browser.wait_for("document.body && document.body.dataset.done", 30.0));
    // no-cors requests resolve whatever the answer; the CORS one fails at its preflight.
    EXPECT_EQ(browser.evaluate("document.body.dataset.done"), "fulfilled,fulfilled,rejected,fulfilled");
    EXPECT_TRUE(read_text_file(store) == store_before) << "a page of another origin changed the store";
    EXPECT_FALSE(fs::exists(boundaries)) << "a page of another origin saved boundaries";
    EXPECT_FALSE(fs::exists(annotated)) << "a page of another origin wrote the store";
    EXPECT_EQ(::waitpid(server.pid, nullptr, WNOHANG), 0) << "a page of another origin stopped the server";

    // The page itself, at the address printed (its token in the query).
    browser.open(url);
    ASSERT_TRUE(browser.wait_for("document.body && document.body.dataset.ready === '1'", 30.0))
        << browser.evaluate("document.getElementById('status') && document.getElementById('status').textContent");
    // The second episode, by a click on its entry in the list.
    browser.click("#episode-demo_1");
    ASSERT_TRUE(browser.wait_for("document.querySelector('#info b').textContent === 'demo_1'", 5.0));
    // Boundary 1 with the keyboard: seven frames on, then B.
    for (int i = 0; i < 7; ++i) browser.press("ArrowRight", "ArrowRight", 39);
    browser.press("b", "KeyB", 66);
    // Boundary 2 with the mouse: a click on the timeline at frame 20 of 30, then B.
    nlohmann::json r = browser.evaluate(
        "(() => { const r = document.getElementById('timeline').getBoundingClientRect(); "
        "return [r.left, r.top, r.width, r.height]; })()");
    browser.click_at(r[0].get<double>() + r[2].get<double>() * 20.5 / 30.0,
                     r[1].get<double>() + r[3].get<double>() / 2);
    browser.press("b", "KeyB", 66);
    EXPECT_TRUE(
        browser.wait_for("document.getElementById('frameinfo').textContent.includes('first frames [0, 7, 20]')", 5.0))
        << browser.evaluate("document.getElementById('frameinfo').textContent");
    // The frame shown is the stored camera frame, decoded by the browser.
    EXPECT_TRUE(
        browser.wait_for("document.getElementById('frame').complete && "
                         "document.getElementById('frame').naturalWidth === 32",
                         5.0));
    browser.click("#save");
    ASSERT_TRUE(browser.wait_for("document.getElementById('status').className === 'ok'", 10.0))
        << browser.evaluate("document.getElementById('status').textContent");
    EXPECT_EQ(read_text_file(boundaries),
              "episode,phase,first_frame,final_progress\ndemo_1,0,0,\ndemo_1,1,7,\n"
              "demo_1,2,20,\n");
    // W saves again and writes the annotated store.
    browser.press("w", "KeyW", 87);
    ASSERT_TRUE(browser.wait_for("document.getElementById('status').textContent.includes('wrote 1 annotated')", 20.0))
        << browser.evaluate("document.getElementById('status').textContent");
    if (const char* shot = std::getenv("PACE_ANNOTATE_SCREENSHOT")) {
      std::ofstream(shot, std::ios::binary) << browser.screenshot();
    }
    browser.click("#quit");
  }
  EXPECT_EQ(server.wait_or_kill(10.0), 0) << "the server did not stop on Quit";

  EXPECT_TRUE(validate_store(annotated).ok());
  Episode e = EpisodeReader(annotated).read("demo_1");
  EXPECT_EQ(e.info.num_phases, 3);
  EXPECT_EQ(e.phase[6], 0);
  EXPECT_EQ(e.phase[7], 1);
  EXPECT_EQ(e.phase[19], 1);
  EXPECT_EQ(e.phase[20], 2);
  EXPECT_FLOAT_EQ(e.progress[29], 1.0f);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace pace
