#pragma once
// Imports LIBERO demo files and plain robomimic files into the project's store.
//
// LIBERO (one file per task): `data` attrs problem_info (JSON with language_instruction),
// env_args, bddl_file_name; demos with obs/{agentview_rgb, eye_in_hand_rgb, gripper_states,
// joint_states, ee_states}, actions, rewards, dones, states. LIBERO demos are successful
// demonstrations. We build obs/proprio = [ee_states, gripper_states] and
// obs/state = [ee_states, gripper_states, joint_states]; the original keys and both image
// streams are kept under their own names. The simulator `states` are not observations and
// are not copied.
//
// robomimic: demos with obs/<key>; keys ending in "_image" are uint8 images
// (agentview_image -> agentview_rgb, robot0_eye_in_hand_image -> eye_in_hand_rgb);
// obs/state = all other keys concatenated in name order; obs/proprio =
// [robot0_eef_pos, robot0_eef_quat, robot0_gripper_qpos] where present. Masks are kept.
#include <string>
#include <vector>

namespace pace {

enum class ImportFormat { kLibero, kRobomimic };
ImportFormat parse_import_format(const std::string& name);  // "libero" | "robomimic"

struct ImportOptions {
  ImportFormat format = ImportFormat::kLibero;
  int64_t step_limit = 0;  // recorded per episode (C_fail's default); 0 = unknown
};

struct ImportResult {
  int64_t episodes = 0;
  int64_t frames = 0;
  int64_t tasks = 0;
};

// Reads every input, validates every episode, and writes `out_path` atomically.
ImportResult import_files(const std::vector<std::string>& inputs, const std::string& out_path,
                          const ImportOptions& options);

}  // namespace pace
