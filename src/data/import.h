#pragma once
// Imports LIBERO demo files and plain robomimic files into the project's store: a user's
// demonstrations and their policy's rollouts, each with its outcome and its origin.
//
// LIBERO (one file per task): `data` attrs problem_info (JSON with language_instruction),
// env_args, bddl_file_name; demos with obs/{agentview_rgb, eye_in_hand_rgb, gripper_states,
// joint_states, ee_states}, actions, rewards, dones, states. We build obs/proprio =
// [ee_states, gripper_states] and obs/state = [ee_states, gripper_states, joint_states]; the
// original keys and both image streams are kept under their own names. The simulator
// `states` are not observations and are not copied.
//
// robomimic: demos with obs/<key>; keys ending in "_image" are uint8 images
// (agentview_image -> agentview_rgb, robot0_eye_in_hand_image -> eye_in_hand_rgb);
// obs/state = all other keys concatenated in name order; obs/proprio =
// [robot0_eef_pos, robot0_eef_quat, robot0_gripper_qpos] where present. Masks are kept.
// The format is checked against the file: a file with LIBERO's `problem_info` imported as
// robomimic (or one without it as LIBERO) is an error that names the right --format.
//
// Outcomes. Demonstrations (source demo) are successes unless an outcome says otherwise.
// A rollout's outcome comes from, in this order:
//   1. the outcomes file (CSV `episode,success` or JSON, see read_episode_outcomes), where
//      an episode is named `demo_3` or, with several input files, `FILE:demo_3`;
//   2. the demo's own attribute `success` (0/1 or a bool; what PACE and many rollout
//      writers record);
//   3. sparse rewards (robomimic's run_trained_agent.py, robosuite's default reward): every
//      reward 0 or 1, success when the last frame's is 1.
// Where the file's own record and the outcomes file disagree, or a rollout has neither, the
// import is refused naming the episode, and nothing is written.
//
// Every episode keeps its origin: `origin_file` (the input's file name) and `origin_demo`
// (its name there); `FILE:DEMO` is unique within a store (a second import of the same demo is
// refused), and boundaries files and outcome files may use it.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "data/episode.h"

namespace pace {

enum class ImportFormat { kLibero, kRobomimic };
ImportFormat parse_import_format(const std::string& name);  // "libero" | "robomimic"

struct ImportOptions {
  ImportFormat format = ImportFormat::kLibero;
  int64_t step_limit = 0;  // recorded per episode (C_fail's default); 0 = unknown
  EpisodeSource source = EpisodeSource::kDemo;  // what every imported episode is
  int64_t round = 0;                            // the post-training round that produced them
  std::string outcomes_path;                    // optional outcomes file (.csv or .json)
  bool append = false;  // add to the existing store at out_path instead of writing a new one
};

struct ImportResult {
  int64_t episodes = 0;
  int64_t frames = 0;
  int64_t tasks = 0;       // tasks of the episodes imported now
  int64_t successes = 0;
  // Where the outcomes came from (rollouts, and demos with a recorded outcome).
  int64_t outcomes_from_file = 0;     // the outcomes file
  int64_t outcomes_from_attr = 0;     // the demo's `success` attribute
  int64_t outcomes_from_rewards = 0;  // sparse rewards
};

// Reads every input, validates every episode, and writes `out_path` atomically (with
// options.append: a copy of the existing store with the new episodes, renamed over it).
ImportResult import_files(const std::vector<std::string>& inputs, const std::string& out_path,
                          const ImportOptions& options);

// An outcomes file, by extension:
//   CSV (header required; blank lines and '#' lines ignored):
//     episode,success
//     demo_0,1
//     rollouts_round1.hdf5:demo_1,0
//   JSON: {"demo_0": true, "demo_1": false} or [{"episode": "demo_0", "success": true}, ...]
// success is 1/0, true/false or success/failure. A bad line is a pace::Error naming the file
// and the row; a name given twice too.
struct EpisodeOutcome {
  bool success = false;
  std::string row;  // "row 3", "demo_1", "[2]": where it was read
};
std::map<std::string, EpisodeOutcome> read_episode_outcomes(const std::string& path);

// The frame count of every demo of an input file (LIBERO or robomimic layout: `num_samples`,
// else the rows of `actions`), by demo name: what `pace credit export` compares with the store.
std::map<std::string, int64_t> source_frame_counts(const std::string& path);

}  // namespace pace
