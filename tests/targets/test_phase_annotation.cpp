#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "core/atomic_file.h"
#include "core/error.h"
#include "data/episode_store.h"
#include "data/validation.h"
#include "support/error_of.h"
#include "support/synthetic_episode.h"
#include "targets/phase_annotation.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
const fs::path dir = testing_support::scratch_dir("phase_annotation");

using testing_support::error_of;

Episode unlabelled(int64_t T, int64_t seed, bool success, int64_t task_id) {
  Episode e = testing_support::make_episode(T, seed, success, /*image_size=*/0, task_id);
  e.phase.assign(static_cast<size_t>(T), -1);
  e.progress.assign(static_cast<size_t>(T), std::nanf(""));
  e.progress_external.clear();
  e.info.num_phases = 0;
  return e;
}

// demo_0 (task 0, success, 20 frames), demo_1 (task 0, failure, 16), demo_2 (task 1, success, 12).
std::string store_path() {
  const std::string path = (dir / "store.h5").string();
  if (fs::exists(path)) return path;
  EpisodeWriter w = EpisodeWriter::create(path);
  w.add(unlabelled(20, 1, true, 0));
  w.add(unlabelled(16, 2, false, 0));
  w.add(unlabelled(12, 3, true, 1));
  w.set_mask("valid", {"demo_2"});
  w.commit();
  return path;
}

const char* kGoodCsv =
    "# phases by hand\n"
    "episode,phase,first_frame,final_progress\n"
    "demo_0,0,0,\n"
    "demo_0,1,8,\n"
    "demo_0,2,15,\n"
    "demo_1,1,10,0.4\n"  // rows of one episode may come in any order
    "demo_1,0,0,\n";

TEST(PhaseAnnotation, ParsesCsvAndJsonToTheSameAnnotations) {
  PhaseAnnotations csv = parse_phase_annotations_csv(kGoodCsv, "b.csv");
  ASSERT_EQ(csv.episodes.size(), 2u);
  EXPECT_EQ(csv.episodes[0].episode, "demo_0");
  EXPECT_EQ(csv.episodes[0].first_frames, (std::vector<int64_t>{0, 8, 15}));
  EXPECT_FALSE(csv.episodes[0].final_progress);
  EXPECT_EQ(csv.episodes[1].first_frames, (std::vector<int64_t>{0, 10}));
  ASSERT_TRUE(csv.episodes[1].final_progress);
  EXPECT_DOUBLE_EQ(*csv.episodes[1].final_progress, 0.4);
  EXPECT_EQ(csv.episodes[1].rows, (std::vector<std::string>{"row 7", "row 6"}));

  PhaseAnnotations json = parse_phase_annotations_json(phase_annotations_to_json(csv), "b.json");
  ASSERT_EQ(json.episodes.size(), 2u);
  EXPECT_EQ(json.episodes[0].first_frames, csv.episodes[0].first_frames);
  EXPECT_EQ(json.episodes[1].first_frames, csv.episodes[1].first_frames);
  EXPECT_DOUBLE_EQ(*json.episodes[1].final_progress, 0.4);
  // CSV round trip, and the CSV writer's exact text.
  EXPECT_EQ(phase_annotations_to_csv(csv),
            "episode,phase,first_frame,final_progress\ndemo_0,0,0,\ndemo_0,1,8,\ndemo_0,2,15,\ndemo_1,0,0,\n"
            "demo_1,1,10,0.4\n");
  EXPECT_EQ(phase_annotations_to_csv(parse_phase_annotations_csv(phase_annotations_to_csv(csv), "x.csv")),
            phase_annotations_to_csv(csv));
}

TEST(PhaseAnnotation, SyntaxErrorsNameTheEpisodeAndRow) {
  const std::string head = "episode,phase,first_frame\n";
  EXPECT_EQ(error_of([&] { parse_phase_annotations_csv(head + "demo_0,0,0\ndemo_0,1,9\ndemo_0,2,5\n", "b.csv"); }),
            "b.csv:demo_0:row 4: phase 2 starts at frame 5, not after phase 1 (frame 9, row 3): boundaries out of "
            "order");
  EXPECT_EQ(error_of([&] { parse_phase_annotations_csv(head + "demo_0,0,0\ndemo_0,2,9\n", "b.csv"); }),
            "b.csv:demo_0:row 3: phase 2 without phase 1 (phases are numbered 0, 1, 2, ...)");
  EXPECT_EQ(error_of([&] { parse_phase_annotations_csv(head + "demo_0,0,0\ndemo_0,0,3\n", "b.csv"); }),
            "b.csv:demo_0:row 3: phase 0 is given twice");
  EXPECT_EQ(error_of([&] { parse_phase_annotations_csv(head + "demo_0,one,0\n", "b.csv"); }),
            "b.csv:demo_0:row 2: phase 'one' is not an integer");
  EXPECT_EQ(error_of([&] { parse_phase_annotations_csv(head + "demo_0,0\n", "b.csv"); }),
            "b.csv:demo_0:row 2: has 2 cells, the header 3");
  EXPECT_EQ(error_of([&] { parse_phase_annotations_csv("episode,phase,start\n", "b.csv"); }),
            "b.csv:row 1: unknown column 'start' (expected episode,phase,first_frame[,final_progress])");
  EXPECT_EQ(error_of([&] {
              parse_phase_annotations_csv("episode,phase,first_frame,final_progress\ndemo_0,0,0,1.5\n", "b.csv");
            }),
            "b.csv:demo_0:row 2: final_progress 1.5 is not in [0, 1]");
  EXPECT_EQ(error_of([&] {
              parse_phase_annotations_csv("episode,phase,first_frame,final_progress\ndemo_0,0,0,0.5\ndemo_0,1,4,\n",
                                          "b.csv");
            }),
            "b.csv:demo_0:row 2: final_progress belongs on the episode's last phase (1), not phase 0");
  EXPECT_EQ(error_of([&] {
              parse_phase_annotations_json(R"({"episodes": [{"episode": "demo_0", "first": [0]}]})", "b.json");
            }),
            "b.json:demo_0:episodes[0]: unknown key 'first'");
  EXPECT_EQ(error_of([&] {
              parse_phase_annotations_json(R"({"episodes": [{"episode": "demo_3", "first_frames": [0, 7, 7]}]})",
                                           "b.json");
            }),
            "b.json:demo_3:episodes[0].first_frames[2]: phase 2 starts at frame 7, not after phase 1 (frame 7, "
            "episodes[0].first_frames[1]): boundaries out of order");
  EXPECT_EQ(error_of([&] { read_phase_annotations((dir / "b.txt").string()); }),
            (dir / "b.txt").string() + ": boundaries file must end in .csv or .json");
}

TEST(PhaseAnnotation, LabelsFollowElapsedTimeAndTheReviewedFinalProgress) {
  EpisodeBoundaries b;
  b.first_frames = {2, 5};
  EpisodePhaseLabels success = phase_labels_from_boundaries(b, 9, true, {});
  EXPECT_EQ(success.phase, (std::vector<int16_t>{-1, -1, 0, 0, 0, 1, 1, 1, 1}));
  EXPECT_TRUE(std::isnan(success.progress[0]));
  EXPECT_FLOAT_EQ(success.progress[2], 1.0f / 3.0f);
  EXPECT_FLOAT_EQ(success.progress[4], 1.0f);
  EXPECT_FLOAT_EQ(success.progress[5], 0.25f);
  EXPECT_FLOAT_EQ(success.progress[8], 1.0f);
  // A failure's unfinished last phase: unknown without an estimate, the stored external
  // estimate when there is one, the reviewed final progress p as p * (i + 1) / n when given.
  EpisodePhaseLabels failure = phase_labels_from_boundaries(b, 9, false, {});
  EXPECT_FLOAT_EQ(failure.progress[4], 1.0f);
  EXPECT_TRUE(std::isnan(failure.progress[6]));
  EpisodePhaseLabels external = phase_labels_from_boundaries(b, 9, false, std::vector<float>(9, 0.3f));
  EXPECT_FLOAT_EQ(external.progress[8], 0.3f);
  b.final_progress = 0.4;
  EpisodePhaseLabels reviewed = phase_labels_from_boundaries(b, 9, false, std::vector<float>(9, 0.3f));
  EXPECT_FLOAT_EQ(reviewed.progress[5], 0.1f);
  EXPECT_FLOAT_EQ(reviewed.progress[8], 0.4f);
  EXPECT_FLOAT_EQ(reviewed.progress[4], 1.0f);  // completed phases keep elapsed time
}

TEST(PhaseAnnotation, FirstFramesReadBackFromStoredLabels) {
  EXPECT_EQ(first_frames_from_phase({0, 0, 1, 1, 1, 2}), (std::vector<int64_t>{0, 2, 5}));
  EXPECT_EQ(first_frames_from_phase({-1, 0, 0, 1}), (std::vector<int64_t>{1, 3}));
  EXPECT_TRUE(first_frames_from_phase({-1, -1}).empty());
  EXPECT_TRUE(first_frames_from_phase({0, 1, 0, 1}).empty());  // slipped back: not a sequence of boundaries
  EXPECT_TRUE(first_frames_from_phase({1, 1, 2}).empty());
}

TEST(PhaseAnnotation, AnnotatesAStoreThatValidates) {
  const std::string out = (dir / "annotated.h5").string();
  AnnotateResult result = annotate_store(store_path(), parse_phase_annotations_csv(kGoodCsv, "b.csv"), "b.csv", out);
  EXPECT_EQ(result.episodes_annotated, 2);
  EXPECT_EQ(result.episodes_total, 3);
  EXPECT_EQ(result.task_phases, (std::map<int64_t, int64_t>{{0, 3}}));
  ValidationReport report = validate_store(out);
  EXPECT_TRUE(report.ok()) << (report.problems.empty() ? "" : report.problems.front());
  EpisodeReader reader(out);
  Episode d0 = reader.read("demo_0");
  Episode d1 = reader.read("demo_1");
  Episode d2 = reader.read("demo_2");
  EXPECT_EQ(d0.info.num_phases, 3);
  EXPECT_EQ(d1.info.num_phases, 3);
  EXPECT_EQ(d2.info.num_phases, 0);  // another task, not annotated: untouched
  EXPECT_EQ(d0.phase[7], 0);
  EXPECT_EQ(d0.phase[8], 1);
  EXPECT_EQ(d0.phase[19], 2);
  EXPECT_FLOAT_EQ(d0.progress[14], 1.0f);
  EXPECT_FLOAT_EQ(d1.progress[15], 0.4f);
  EXPECT_FLOAT_EQ(d1.progress[10], 0.4f / 6.0f);
  EXPECT_EQ(d2.phase, std::vector<int16_t>(12, -1));
  // Everything else is carried over.
  Episode original = EpisodeReader(store_path()).read("demo_0");
  EXPECT_EQ(d0.actions.values, original.actions.values);
  EXPECT_EQ(d0.float_obs.at("state").values, original.float_obs.at("state").values);
  EXPECT_EQ(reader.dataset_info().masks.at("valid"), std::vector<std::string>{"demo_2"});
}

TEST(PhaseAnnotation, BadBoundariesAreOneLineAndWriteNothing) {
  const std::string out = (dir / "never.h5").string();
  const std::string head = "episode,phase,first_frame,final_progress\n";
  auto attempt = [&](const std::string& body) {
    return error_of(
        [&] { annotate_store(store_path(), parse_phase_annotations_csv(head + body, "b.csv"), "b.csv", out); });
  };
  EXPECT_EQ(attempt("demo_0,0,0,\ndemo_9,0,0,\n"), "b.csv:demo_9:row 3: no such episode in " + store_path() +
                                                     " (its names: demo_0..demo_2; `pace data inspect " + store_path() +
                                                     " --episodes` lists them)");
  EXPECT_EQ(attempt("demo_0,0,0,\ndemo_0,1,20,\n"),
            "b.csv:demo_0:row 3: phase 1 starts at frame 20, past the end of the episode (20 frames)");
  EXPECT_EQ(attempt("demo_0,0,0,0.5\n"),
            "b.csv:demo_0:row 2: final_progress is only for a failed episode's unfinished last phase; this episode "
            "succeeded");
  // Tasks: demo_0 and demo_2 are different tasks, so 3 and 2 phases are fine; a third
  // successful episode of task 0 with another count is not.
  const std::string fine = (dir / "fine.h5").string();
  annotate_store(store_path(), parse_phase_annotations_csv(head + "demo_0,0,0,\ndemo_0,1,5,\ndemo_2,0,0,\n", "b.csv"),
                 "b.csv", fine);
  EXPECT_EQ(EpisodeReader(fine).read("demo_2").info.num_phases, 1);
  const std::string two_tasks = (dir / "two_tasks.h5").string();
  {
    EpisodeWriter w = EpisodeWriter::create(two_tasks);
    w.add(unlabelled(20, 1, true, 0));
    w.add(unlabelled(20, 2, true, 0));
    w.add(unlabelled(20, 3, false, 0));
    w.commit();
  }
  auto attempt_on = [&](const std::string& store, const std::string& body) {
    return error_of([&] { annotate_store(store, parse_phase_annotations_csv(head + body, "b.csv"), "b.csv", out); });
  };
  EXPECT_EQ(attempt_on(two_tasks, "demo_0,0,0,\ndemo_0,1,5,\ndemo_1,0,0,\ndemo_1,1,4,\ndemo_1,2,9,\n"),
            "b.csv:demo_1:row 6: task 'task_0' has 2 phases in demo_0 (row 3) but 3 here: successful episodes of a "
            "task must agree on the number of phases");
  EXPECT_EQ(attempt_on(two_tasks, "demo_0,0,0,\ndemo_0,1,5,\ndemo_2,0,0,\ndemo_2,1,4,\ndemo_2,2,9,\n"),
            "b.csv:demo_2:row 6: a failed episode marks 3 phases, more than the 2 of the task's successful episodes "
            "(demo_0)");
  EXPECT_FALSE(fs::exists(out));
  for (const auto& entry : fs::directory_iterator(dir)) {
    EXPECT_EQ(entry.path().string().find(".tmp."), std::string::npos) << entry.path();
  }
}

TEST(PhaseAnnotation, EpisodesMayBeNamedByTheirOriginFileAndDemo) {
  // Imported episodes: the user's own names FILE:DEMO, as `pace data import` records them.
  const std::string store = (dir / "imported.h5").string();
  {
    EpisodeWriter w = EpisodeWriter::create(store);
    for (int i = 0; i < 3; ++i) {
      Episode e = unlabelled(20, i + 1, i != 1, 0);
      e.info.origin_file = "my_robot_demo.hdf5";
      e.info.origin_demo = "demo_" + std::to_string(i + 40);
      w.add(e);
    }
    w.commit();
  }
  const std::string head = "episode,phase,first_frame,final_progress\n";
  const std::string out = (dir / "imported_annotated.h5").string();
  AnnotateResult result = annotate_store(
      store,
      parse_phase_annotations_csv(head + "my_robot_demo.hdf5:demo_40,0,0,\nmy_robot_demo.hdf5:demo_40,1,9,\n"
                                         "demo_2,0,0,\ndemo_2,1,11,\n",
                                  "b.csv"),
      "b.csv", out);
  EXPECT_EQ(result.episodes_annotated, 2);
  EpisodeReader reader(out);
  EXPECT_EQ(reader.read("demo_0").phase[9], 1);
  EXPECT_EQ(reader.read("demo_0").phase[8], 0);
  EXPECT_EQ(reader.read("demo_2").phase[11], 1);
  EXPECT_EQ(reader.read("demo_1").phase[0], -1);
  // One episode under both of its names is two annotations of it.
  EXPECT_EQ(error_of([&] {
              annotate_store(store,
                             parse_phase_annotations_csv(head + "demo_0,0,0,\nmy_robot_demo.hdf5:demo_40,0,0,\n", "b.csv"),
                             "b.csv", (dir / "never2.h5").string());
            }),
            "b.csv:my_robot_demo.hdf5:demo_40:row 3: is demo_0, already annotated as demo_0 (row 2)");
  // An unknown name lists both kinds of names.
  EXPECT_EQ(error_of([&] {
              annotate_store(store, parse_phase_annotations_csv(head + "my_robot_demo.hdf5:demo_0,0,0,\n", "b.csv"),
                             "b.csv", (dir / "never2.h5").string());
            }),
            "b.csv:my_robot_demo.hdf5:demo_0:row 2: no such episode in " + store +
                " (its names: demo_0..demo_2, or as imported, e.g. my_robot_demo.hdf5:demo_40; `pace data inspect " +
                store + " --episodes` lists them)");
  EXPECT_FALSE(fs::exists(dir / "never2.h5"));
}

TEST(PhaseAnnotation, WritesInPlaceAndFromFiles) {
  const std::string store = (dir / "in_place.h5").string();
  fs::copy_file(store_path(), store, fs::copy_options::overwrite_existing);
  const std::string boundaries = (dir / "b.json").string();
  write_phase_annotations(boundaries, parse_phase_annotations_csv(kGoodCsv, "b.csv"));
  annotate_store(store, read_phase_annotations(boundaries), boundaries, store);
  EXPECT_EQ(EpisodeReader(store).read("demo_0").phase[8], 1);
  EXPECT_TRUE(validate_store(store).ok());
}

TEST(PhaseAnnotation, ValidateRefusesATaskWhoseEpisodesDisagreeOnPhases) {
  const std::string path = (dir / "disagree.h5").string();
  {
    EpisodeWriter w = EpisodeWriter::create(path);
    Episode a = unlabelled(10, 1, true, 0);
    Episode b = unlabelled(10, 2, true, 0);
    a.info.num_phases = 3;
    b.info.num_phases = 4;
    w.add(a);
    w.add(b);
    w.commit();
  }
  ValidationReport report = validate_store(path);
  ASSERT_EQ(report.problems.size(), 1u);
  EXPECT_EQ(report.problems[0], path + ":demo_1:num_phases: num_phases = 4 but demo_0 of the same task has 3");
}

}  // namespace
}  // namespace pace
