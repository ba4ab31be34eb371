#pragma once
// Manual phase annotation of a store (paper, "Phase-progress supervision": real-robot phase
// boundaries are annotated by hand; intra-phase progress follows normalised elapsed time,
// except in the final incomplete phase of a failure, where a reviewed estimate is used).
//
// An annotation gives, per episode (the store's demo_i, or FILE:DEMO of an imported one), the first frame of each phase (phase 0, 1, ...), and
// optionally the progress that a failed episode reached at its last frame. Two file forms:
//
//   CSV (header required; blank lines and lines starting with '#' are ignored):
//     episode,phase,first_frame,final_progress
//     demo_0,0,0,
//     demo_0,1,41,
//     demo_1,0,0,
//     demo_1,1,50,0.4        <- final_progress only on a failed episode's last phase
//   JSON:
//     {"episodes": [{"episode": "demo_0", "first_frames": [0, 41]},
//                   {"episode": "demo_1", "first_frames": [0, 50], "final_progress": 0.4}]}
//
// annotate_store checks the whole file against the store before anything is written, then
// writes `phase`, `progress` and per-task `num_phases` into a new store, atomically.
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace pace {

class EpisodeReader;

struct EpisodeBoundaries {
  std::string episode;                   // demo name in the store
  std::vector<int64_t> first_frames;     // first_frames[k]: first frame of phase k
  std::vector<std::string> rows;         // where each boundary came from: "row 4", "episodes[2].first_frames[1]"
  std::optional<double> final_progress;  // progress in [0,1] reached at the last frame (failures only)
  std::string where() const { return rows.empty() ? "" : rows.back(); }
};

struct PhaseAnnotations {
  std::vector<EpisodeBoundaries> episodes;  // in order of first appearance in the file
};

// Parsing: a syntax error, a duplicate (episode, phase), phases that are not 0, 1, 2, ... or
// first frames that do not increase is a pace::Error naming the file, the episode and the row.
PhaseAnnotations parse_phase_annotations_csv(const std::string& text, const std::string& file);
PhaseAnnotations parse_phase_annotations_json(const std::string& text, const std::string& file);
// By extension: .csv or .json.
PhaseAnnotations read_phase_annotations(const std::string& path);
std::string phase_annotations_to_csv(const PhaseAnnotations& annotations);
std::string phase_annotations_to_json(const PhaseAnnotations& annotations);
// Atomic, by extension (.csv or .json); a bad extension is an error before anything is written.
void write_phase_annotations(const std::string& path, const PhaseAnnotations& annotations);

// Per-frame labels from one episode's boundaries: frames before phase 0's first frame are
// unknown (-1); progress is progress_labels() of targets/phase_progress.h, except that the
// final incomplete phase of a failure with final_progress p ramps as p * (i + 1) / n.
struct EpisodePhaseLabels {
  std::vector<int16_t> phase;
  std::vector<float> progress;
};
EpisodePhaseLabels phase_labels_from_boundaries(const EpisodeBoundaries& boundaries, int64_t num_frames, bool success,
                                                const std::vector<float>& progress_external);

// The boundaries an episode's stored phase labels imply (the page starts from them): one per
// run of a known phase in order 0, 1, 2, ...; empty when the labels are unknown or do not
// read as consecutive phases (e.g. a benchmark rollout that slipped back a phase).
std::vector<int64_t> first_frames_from_phase(const std::vector<int16_t>& phase);

// Rewrites every episode name to the store's: a boundaries file may name an imported episode
// by the store's `demo_i` or by its origin `FILE:DEMO` (the input file's name and its demo
// name there, as `pace data inspect --episodes` lists it). An unknown name, or one episode
// named twice, is a pace::Error naming the file, the name and its row.
PhaseAnnotations resolve_episode_names(const EpisodeReader& store, PhaseAnnotations annotations,
                                       const std::string& annotations_file);

// Checks the annotations against the store (names as resolve_episode_names accepts them): every episode exists, boundaries lie inside it,
// final_progress only on failures, and the successful episodes of a task agree on the number
// of phases (failures may stop earlier). Returns num_phases per task_id of every annotated
// task. `annotations_file` names the file in errors.
std::map<int64_t, int64_t> check_phase_annotations(const EpisodeReader& store, const PhaseAnnotations& annotations,
                                                   const std::string& annotations_file);

struct AnnotateResult {
  int64_t episodes_annotated = 0;
  int64_t episodes_total = 0;
  std::map<int64_t, int64_t> task_phases;  // task_id -> num_phases written
};

// Reads store_path, applies the annotations and writes out_path atomically (out_path may be
// store_path: the original is replaced only once the new file is complete). Episodes not
// annotated keep their labels; every episode of an annotated task gets its num_phases.
AnnotateResult annotate_store(const std::string& store_path, const PhaseAnnotations& annotations,
                              const std::string& annotations_file, const std::string& out_path);

}  // namespace pace
