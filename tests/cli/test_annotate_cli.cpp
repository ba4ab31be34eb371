// `pace data annotate` from a boundaries file, and README's walkthrough on a LIBERO-layout file:
// import, annotate from a CSV, `pace critic train --variant full`, `pace credit label`, and the
// labels re-keyed by the user's own demo names (scripts/labels_by_origin.py). And the server of
// `--serve` as a hostile client meets it: requests without the token, from another Host or
// Origin, of another Content-Type or too large, all refused with nothing changed; --port; a
// save whose store write fails.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "data/episode_store.h"
#include "data/labels_store.h"
#include "support/browser.h"
#include "support/libero_file.h"
#include "support/local_http.h"
#include "support/run_command.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
using testing_support::ChildProcess;
using testing_support::http_exchange;
using testing_support::http_request_text;
using testing_support::run_command;
using testing_support::served_address;
using testing_support::ServedAddress;

// A file's bytes ("" when it does not exist), to say that a refused request changed nothing.
std::string bytes_of(const std::string& path) { return fs::exists(path) ? read_text_file(path) : ""; }

class AnnotateCli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("pace_annotate_cli_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
    // Two tasks, one file each, as LIBERO ships them: 3 phases, 4 demos of 30-33 frames.
    testing_support::write_libero_demo_file(path("KITCHEN_SCENE3_turn_on_the_stove_demo.hdf5"),
                                            "KITCHEN_SCENE3_turn_on_the_stove",
                                            "turn on the stove and put the pot on it", 4, 30, 3);
    testing_support::write_libero_demo_file(path("LIVING_ROOM_SCENE2_put_both_demo.hdf5"),
                                            "LIVING_ROOM_SCENE2_put_both", "put both boxes in the basket", 4, 30, 3);
    auto r = run_command(bin() + " data import " + path("KITCHEN_SCENE3_turn_on_the_stove_demo.hdf5") + " " +
                         path("LIVING_ROOM_SCENE2_put_both_demo.hdf5") + " --format libero --step-limit 60 --out " +
                         path("libero.h5"));
    import_output_ = r.output;
    import_exit_ = r.exit_code;
    // Boundaries at a third and two thirds of each demo, as a person would mark them.
    std::string csv = "episode,phase,first_frame,final_progress\n";
    for (int i = 0; i < 8; ++i) {
      const int64_t T = 30 + i % 4;
      csv += "demo_" + std::to_string(i) + ",0,0,\n";
      csv += "demo_" + std::to_string(i) + ",1," + std::to_string(T / 3) + ",\n";
      csv += "demo_" + std::to_string(i) + ",2," + std::to_string(2 * T / 3) + ",\n";
    }
    write_text_file_atomically(path("boundaries.csv"), csv);
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }
  static std::string path(const std::string& name) { return (dir_ / name).string(); }
  static std::string bin() { return PACE_BINARY; }

  static fs::path dir_;
  static std::string import_output_;
  static int import_exit_;
};
fs::path AnnotateCli::dir_;
std::string AnnotateCli::import_output_;
int AnnotateCli::import_exit_ = -1;

TEST_F(AnnotateCli, BadBoundariesAreOneLineExitOneAndNoStore) {
  ASSERT_EQ(import_exit_, 0) << import_output_;
  const std::string out = path("never.h5");
  write_text_file_atomically(path("unknown.csv"), "episode,phase,first_frame\ndemo_0,0,0\ndemo_42,0,0\n");
  auto unknown = run_command(bin() + " data annotate " + path("libero.h5") + " --boundaries " + path("unknown.csv") +
                             " --out " + out);
  EXPECT_EQ(unknown.exit_code, 1);
  EXPECT_EQ(unknown.output,
            "pace: error: " + path("unknown.csv") + ":demo_42:row 3: no such episode in " + path("libero.h5") +
                " (its names: demo_0..demo_7, or as imported, e.g. KITCHEN_SCENE3_turn_on_the_stove_demo.hdf5:demo_0; "
                "`pace data inspect " + path("libero.h5") + " --episodes` lists them)\n");
  write_text_file_atomically(path("late.json"),
                             R"({"episodes": [{"episode": "demo_1", "first_frames": [0, 12, 31]}]})");
  auto late = run_command(bin() + " data annotate " + path("libero.h5") + " --boundaries " + path("late.json") +
                          " --out " + out);
  EXPECT_EQ(late.exit_code, 1);
  EXPECT_EQ(late.output, "pace: error: " + path("late.json") +
                             ":demo_1:episodes[0].first_frames[2]: phase 2 starts at frame 31, past the end of the "
                             "episode (31 frames)\n");
  auto no_file = run_command(bin() + " data annotate " + path("libero.h5") + " --out " + out);
  EXPECT_EQ(no_file.exit_code, 1);
  EXPECT_EQ(no_file.output, "pace: error: --boundaries: needs --boundaries FILE (or --serve)\n");
  EXPECT_FALSE(fs::exists(out));
  auto help = run_command(bin() + " data annotate --help");
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_NE(help.output.find("Example: pace data annotate libero10.h5 --boundaries"), std::string::npos);
}

TEST_F(AnnotateCli, WalkthroughFromLiberoFilesToLabelsUnderTheUsersDemoNames) {
  ASSERT_EQ(import_exit_, 0) << import_output_;
  auto before = run_command(bin() + " data inspect " + path("libero.h5"));
  EXPECT_NE(before.output.find("phase coverage 0.0%"), std::string::npos) << before.output;
  // Without phase labels only the raw critic can be trained.
  auto refused =
      run_command(bin() + " critic train --data " + path("libero.h5") + " --variant full --out " + path("never.pt"));
  EXPECT_EQ(refused.exit_code, 1);
  EXPECT_NE(refused.output.find("needs phase labels"), std::string::npos) << refused.output;

  auto annotate = run_command(bin() + " data annotate " + path("libero.h5") + " --boundaries " +
                              path("boundaries.csv") + " --out " + path("annotated.h5"));
  ASSERT_EQ(annotate.exit_code, 0) << annotate.output;
  EXPECT_EQ(annotate.output,
            "annotated 8 of 8 episodes (task 0: 3 phases, task 1: 3 phases) into " + path("annotated.h5") + "\n");
  auto validate = run_command(bin() + " data validate " + path("annotated.h5"));
  EXPECT_EQ(validate.exit_code, 0) << validate.output;
  auto after = run_command(bin() + " data inspect " + path("annotated.h5"));
  EXPECT_NE(after.output.find("phase coverage 100.0%, progress coverage 100.0%"), std::string::npos) << after.output;

  // The critic of the paper on the annotated demos (tiny: seconds), then credit labels.
  write_text_file_atomically(
      path("tiny.toml"),
      "[critic]\nobs_keys = [\"state\"]\nframe_dim = 16\nvector_hidden = 16\nkey_embed = 16\nwindow_radius = 3\n"
      "temporal_layers = 1\ntemporal_heads = 2\ntemporal_ff = 32\nmotion_dim = 16\nhidden_dim = 16\n"
      "base_hidden = 32\ncorrection_hidden = 16\nnum_bins = 51\nstage1_epochs = 2\nstage2_epochs = 1\n"
      // Demonstrations only: without this every frame would be positive (protection).
      "[credit]\ndemos_positive = false\n");
  auto train = run_command(bin() + " critic train --data " + path("annotated.h5") + " --variant full --config " +
                           path("tiny.toml") + " --out " + path("critic.pt"));
  ASSERT_EQ(train.exit_code, 0) << train.output;
  auto label = run_command(bin() + " credit label --critic " + path("critic.pt") + " --data " + path("annotated.h5") +
                           " --out " + path("labels.h5") + " --config " + path("tiny.toml"));
  ASSERT_EQ(label.exit_code, 0) << label.output;

  // Labels are keyed by the store's names; the store says where each came from.
  LabelsFile labels = read_labels(path("labels.h5"));
  EpisodeReader store(path("annotated.h5"));
  ASSERT_EQ(labels.episodes.size(), 8u);
  for (const auto& info : store.episodes()) {
    const int index = std::stoi(info.name.substr(5));
    EXPECT_EQ(info.origin_file,
              index < 4 ? "KITCHEN_SCENE3_turn_on_the_stove_demo.hdf5" : "LIVING_ROOM_SCENE2_put_both_demo.hdf5");
    EXPECT_EQ(info.origin_demo, "demo_" + std::to_string(index % 4));
    EXPECT_EQ(labels.episodes.at(info.name).length(), info.num_samples);
    EXPECT_EQ(labels.episodes.at(info.name).ints.count("condition"), 1u);
  }
  int64_t positive = 0, negative = 0;
  for (const auto& [name, columns] : labels.episodes) {
    for (int16_t c : columns.ints.at("condition")) {
      positive += c == 1;
      negative += c == 2;
    }
  }
  EXPECT_GT(positive, 0);
  EXPECT_GT(negative, 0);

  // README's re-keying script, where Python has h5py.
  if (run_command("/usr/bin/python3 -c 'import h5py'").exit_code != 0) {
    GTEST_SKIP() << "python3 with h5py missing: scripts/labels_by_origin.py not run";
  }
  auto rekey = run_command("/usr/bin/python3 " + std::string(PACE_SOURCE_DIR) + "/scripts/labels_by_origin.py " +
                           path("annotated.h5") + " " + path("labels.h5") + " " + path("by_origin.h5"));
  ASSERT_EQ(rekey.exit_code, 0) << rekey.output;
  H5::H5File by_origin(path("by_origin.h5"), H5F_ACC_RDONLY);
  H5::Group demo = by_origin.openGroup("LIVING_ROOM_SCENE2_put_both_demo.hdf5/demo_2");
  EXPECT_EQ(hdf5::read_string_attr(demo, "pace_demo").value_or(""), "demo_6");
  EXPECT_EQ(hdf5::read_float_vector(demo, "credit"), labels.episodes.at("demo_6").floats.at("credit"));
}

// The page's own requests, as it sends them: token header, own Host and Origin, JSON.
std::string page_post(const ServedAddress& a, const std::string& target, const std::string& body) {
  const std::string host = "127.0.0.1:" + std::to_string(a.port);
  return http_request_text(
      "POST", target,
      {"Host: " + host, "Origin: http://" + host, "X-Pace-Token: " + a.token, "Content-Type: application/json"}, &body);
}
std::string page_get(const ServedAddress& a, const std::string& target) {
  return http_request_text("GET", target, {"Host: 127.0.0.1:" + std::to_string(a.port), "X-Pace-Token: " + a.token});
}

TEST_F(AnnotateCli, ServeRefusesEveryRequestWithoutTokenHostOriginOrJsonAndChangesNothing) {
  ASSERT_EQ(import_exit_, 0) << import_output_;
  // The default outputs: the boundaries beside the store, 'write store' into the store itself.
  const std::string store = path("served.h5"), boundaries = path("served.boundaries.csv");
  fs::copy_file(path("libero.h5"), store, fs::copy_options::overwrite_existing);
  fs::copy_file(path("boundaries.csv"), boundaries, fs::copy_options::overwrite_existing);
  ChildProcess server = ChildProcess::start({PACE_BINARY, "data", "annotate", store, "--serve", "--port", "0"});
  const std::string banner = server.read_line(30.0);
  const ServedAddress a = served_address(banner);
  ASSERT_GT(a.port, 0) << "server printed: " << banner;
  // 256 bits from the OS, in hex; a new one on every run.
  ASSERT_EQ(a.token.size(), 64u) << banner;
  EXPECT_EQ(a.token.find_first_not_of("0123456789abcdef"), std::string::npos) << a.token;
  const std::string store_before = bytes_of(store), boundaries_before = bytes_of(boundaries);

  const std::string own = "127.0.0.1:" + std::to_string(a.port);
  const std::string other_local = "127.0.0.1:" + std::to_string(a.port == 65535 ? 1 : a.port + 1);
  const std::string token = "X-Pace-Token: " + a.token;
  std::string wrong_token = a.token;
  wrong_token.back() = wrong_token.back() == '0' ? '1' : '0';
  // Marks that differ from the file's, written into the store: what an attacker would send.
  const std::string save = R"({"episodes": [{"episode": "demo_0", "first_frames": [0, 5, 20]}], "write_store": true})";
  const std::string json = "Content-Type: application/json";
  struct Attempt {
    std::string what, request;
    int status;
  };
  const std::string big_head = "POST /api/save HTTP/1.1\r\nHost: " + own + "\r\n" + token + "\r\n" + json +
                               "\r\nContent-Length: " + std::to_string(9 << 20) + "\r\nConnection: close\r\n\r\n";
  const std::vector<Attempt> attempts{
      {"no token", http_request_text("POST", "/api/save", {"Host: " + own, json}, &save), 403},
      {"wrong token",
       http_request_text("POST", "/api/save", {"Host: " + own, "X-Pace-Token: " + wrong_token, json}, &save), 403},
      {"short token",
       http_request_text("POST", "/api/save", {"Host: " + own, "X-Pace-Token: " + a.token.substr(0, 32), json}, &save),
       403},
      {"wrong token in the query",
       http_request_text("POST", "/api/save?token=" + wrong_token, {"Host: " + own, json}, &save), 403},
      {"foreign Host",
       http_request_text("POST", "/api/save", {"Host: evil.example:" + std::to_string(a.port), token, json}, &save),
       403},
      {"Host of another port", http_request_text("POST", "/api/save", {"Host: " + other_local, token, json}, &save),
       403},
      {"no Host", http_request_text("POST", "/api/save", {token, json}, &save), 403},
      {"foreign Origin",
       http_request_text("POST", "/api/save", {"Host: " + own, "Origin: http://evil.example", token, json}, &save),
       403},
      {"Origin of another local page",
       http_request_text("POST", "/api/save", {"Host: " + own, "Origin: http://" + other_local, token, json}, &save),
       403},
      {"Origin null", http_request_text("POST", "/api/save", {"Host: " + own, "Origin: null", token, json}, &save),
       403},
      {"text/plain body",
       http_request_text("POST", "/api/save", {"Host: " + own, token, "Content-Type: text/plain"}, &save), 403},
      {"form body",
       http_request_text("POST", "/api/save",
                         {"Host: " + own, token, "Content-Type: application/x-www-form-urlencoded"}, &save),
       403},
      {"no Content-Type", http_request_text("POST", "/api/save", {"Host: " + own, token}, &save), 403},
      {"body over 8 MiB", big_head + std::string(4096, ' '), 413},
      {"chunked body",
       "POST /api/save HTTP/1.1\r\nHost: " + own + "\r\n" + token + "\r\n" + json +
           "\r\nTransfer-Encoding: chunked\r\nConnection: close\r\n\r\n5\r\n{\"a\":\r\n0\r\n\r\n",
       403},
      {"gzip body",
       http_request_text("POST", "/api/save", {"Host: " + own, token, json, "Content-Encoding: gzip"}, &save), 403},
      {"quit without token", http_request_text("POST", "/api/quit", {"Host: " + own, json}, &save), 403},
      {"quit from a foreign Origin",
       http_request_text("POST", "/api/quit", {"Host: " + own, "Origin: http://evil.example", token, json}, &save),
       403},
      {"quit as text/plain",
       http_request_text("POST", "/api/quit", {"Host: " + own, token, "Content-Type: text/plain"}, &save), 403},
      {"session without token", http_request_text("GET", "/api/session", {"Host: " + own}), 403},
      {"session by a rebinding page", http_request_text("GET", "/api/session", {"Host: evil.example", token}), 403},
      {"frame without token",
       http_request_text("GET", "/api/frame?episode=demo_0&t=0&camera=agentview_rgb", {"Host: " + own}), 403},
      {"page without token", http_request_text("GET", "/", {"Host: " + own}), 403},
      {"PUT", http_request_text("PUT", "/api/save", {"Host: " + own, token, json}, &save), 403},
  };
  for (const Attempt& attempt : attempts) {
    const testing_support::HttpReply reply = http_exchange(a.port, attempt.request);
    EXPECT_EQ(reply.status, attempt.status) << attempt.what << ": " << reply.head << "\n" << reply.body;
    EXPECT_NE(reply.body.find("\"error\""), std::string::npos) << attempt.what << ": " << reply.body;
    EXPECT_EQ(reply.body.find("saved"), std::string::npos) << attempt.what << ": " << reply.body;
    EXPECT_TRUE(bytes_of(store) == store_before) << attempt.what << " changed the store";
    EXPECT_EQ(bytes_of(boundaries), boundaries_before) << attempt.what << " changed the boundaries file";
  }
  // Still serving, to the page's own requests: the session, a frame, the page (by the token in
  // its query string, as the address and the <img> frames carry it).
  const testing_support::HttpReply session = http_exchange(a.port, page_get(a, "/api/session"));
  ASSERT_EQ(session.status, 200) << session.body;
  EXPECT_NE(session.body.find("\"demo_7\""), std::string::npos);
  const testing_support::HttpReply frame = http_exchange(
      a.port, http_request_text("GET", "/api/frame?episode=demo_0&t=0&camera=agentview_rgb&token=" + a.token,
                                {"Host: localhost:" + std::to_string(a.port)}));
  EXPECT_EQ(frame.status, 200) << frame.body;
  EXPECT_EQ(frame.body.size() > 8 ? frame.body.substr(1, 3) : frame.body, "PNG");
  const testing_support::HttpReply page =
      http_exchange(a.port, http_request_text("GET", "/?token=" + a.token, {"Host: " + own}));
  EXPECT_EQ(page.status, 200);
  EXPECT_NE(page.body.find("X-Pace-Token"), std::string::npos);
  EXPECT_NE(page.head.find("X-Frame-Options: DENY"), std::string::npos) << page.head;
  // The same save, sent as the page sends it, is done.
  const testing_support::HttpReply saved = http_exchange(a.port, page_post(a, "/api/save", save));
  EXPECT_EQ(saved.status, 200) << saved.body;
  EXPECT_NE(saved.body.find("saved 1 episode(s) to " + boundaries + "; wrote 1 annotated episode(s) into " + store),
            std::string::npos)
      << saved.body;
  EXPECT_EQ(bytes_of(boundaries), "episode,phase,first_frame,final_progress\ndemo_0,0,0,\ndemo_0,1,5,\ndemo_0,2,20,\n");
  EXPECT_EQ(EpisodeReader(store).read("demo_0").phase[5], 1);
  const testing_support::HttpReply quit = http_exchange(a.port, page_post(a, "/api/quit", "{}"));
  EXPECT_EQ(quit.status, 200) << quit.body;
  EXPECT_EQ(server.wait_or_kill(10.0), 0) << "the server did not stop on the page's Quit";
}

TEST_F(AnnotateCli, ServeListensOnTheGivenPortAndAPortInUseIsOneLine) {
  ASSERT_EQ(import_exit_, 0) << import_output_;
  const std::string store = path("libero.h5");
  const int port = testing_support::free_local_port();
  const std::string boundaries = path("port.boundaries.csv");
  // --port before FILE, as a user may write it.
  ChildProcess server = ChildProcess::start(
      {PACE_BINARY, "data", "annotate", "--port", std::to_string(port), store, "--serve", "--boundaries", boundaries});
  const ServedAddress a = served_address(server.read_line(30.0));
  ASSERT_EQ(a.port, port);
  EXPECT_EQ(a.url, "http://127.0.0.1:" + std::to_string(port) + "/?token=" + a.token);
  EXPECT_EQ(http_exchange(port, page_get(a, "/api/session")).status, 200);
  // A second server on the same port: one line, exit 1 (not a second listener on the port).
  auto busy = run_command(std::string(PACE_BINARY) + " data annotate " + store + " --serve --port " +
                          std::to_string(port) + " --boundaries " + boundaries);
  EXPECT_EQ(busy.exit_code, 1);
  EXPECT_EQ(busy.output, "pace: error: --port: cannot listen on 127.0.0.1:" + std::to_string(port) +
                             ": the port is already in use (choose another, or 0 for any free port)\n");
  EXPECT_EQ(http_exchange(port, page_post(a, "/api/quit", "{}")).status, 200);
  EXPECT_EQ(server.wait_or_kill(10.0), 0);
  EXPECT_FALSE(fs::exists(boundaries));
  // A port held by another program, as well.
  testing_support::LocalListener taken;
  auto held = run_command(std::string(PACE_BINARY) + " data annotate " + store + " --serve --port " +
                          std::to_string(taken.port()) + " --boundaries " + boundaries);
  EXPECT_EQ(held.exit_code, 1);
  EXPECT_NE(held.output.find("the port is already in use"), std::string::npos) << held.output;
  auto bad = run_command(std::string(PACE_BINARY) + " data annotate " + store + " --serve --port 70000");
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_EQ(bad.output, "pace: error: --port: must be in 0..65535\n");
  auto help = run_command(std::string(PACE_BINARY) + " data annotate --help");
  EXPECT_NE(help.output.find("this machine only"), std::string::npos) << help.output;
}

TEST_F(AnnotateCli, ServeSavesBothFilesOrNeither) {
  ASSERT_EQ(import_exit_, 0) << import_output_;
  const std::string store = path("both.h5"), boundaries = path("both.boundaries.csv");
  fs::copy_file(path("libero.h5"), store, fs::copy_options::overwrite_existing);
  fs::copy_file(path("boundaries.csv"), boundaries, fs::copy_options::overwrite_existing);
  // 'write store' into a folder: the store's write fails at its very end (the rename).
  const std::string out = path("out_is_a_folder");
  fs::create_directories(out + "/inside");
  ChildProcess server = ChildProcess::start(
      {PACE_BINARY, "data", "annotate", store, "--serve", "--port", "0", "--boundaries", boundaries, "--out", out});
  const ServedAddress a = served_address(server.read_line(30.0));
  ASSERT_GT(a.port, 0);
  const std::string store_before = bytes_of(store), boundaries_before = bytes_of(boundaries);
  const std::string marks = R"({"episodes": [{"episode": "demo_3", "first_frames": [0, 4, 9]}]})";
  const testing_support::HttpReply failed =
      http_exchange(a.port, page_post(a, "/api/save", marks.substr(0, marks.size() - 1) + R"(, "write_store": true})"));
  EXPECT_EQ(failed.status, 400) << failed.body;
  EXPECT_NE(failed.body.find(out + ": cannot rename temporary file into place"), std::string::npos) << failed.body;
  EXPECT_EQ(bytes_of(boundaries), boundaries_before) << "a failed store write left the boundaries rewritten";
  EXPECT_TRUE(bytes_of(store) == store_before);
  for (const auto& entry : fs::directory_iterator(dir_)) {
    EXPECT_EQ(entry.path().filename().string().find(".tmp."), std::string::npos) << entry.path();
  }
  // Without the store, the boundaries alone are saved.
  const testing_support::HttpReply saved = http_exchange(a.port, page_post(a, "/api/save", marks));
  EXPECT_EQ(saved.status, 200) << saved.body;
  EXPECT_EQ(bytes_of(boundaries), "episode,phase,first_frame,final_progress\ndemo_3,0,0,\ndemo_3,1,4,\ndemo_3,2,9,\n");
  EXPECT_TRUE(bytes_of(store) == store_before);
  EXPECT_EQ(http_exchange(a.port, page_post(a, "/api/quit", "{}")).status, 200);
  EXPECT_EQ(server.wait_or_kill(10.0), 0);
}

}  // namespace
}  // namespace pace
