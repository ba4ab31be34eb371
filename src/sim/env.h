#pragma once
// One environment running one task: owns the compiled model, its data and (when images are
// asked for) a renderer. Same task, same init_state and same actions give bitwise the same
// trajectory: reset() starts from mj_resetData and nothing outside the arguments is read.
#include <mujoco/mujoco.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "sim/task.h"
#include "sim/world.h"

namespace pace::sim {

inline constexpr int kActionSize = 7;
inline constexpr int kProprioSize = 8;  // hand pos (3), hand quat wxyz (4), finger width (1)
inline constexpr int kStateSize = kProprioSize + 7 * kMaxEntities + 2;  // + entity poses, drawer, knob
// Largest square picture Env::render draws (figures, videos); observations stay at 8..128.
inline constexpr int kMaxRenderSize = 512;

struct EnvOptions {
  bool state = true;             // fill Observation::state / proprio
  bool agentview_rgb = false;    // render the agent-view camera
  bool eye_in_hand_rgb = false;  // render the wrist camera
  int image_size = 64;           // square images, 8..128
};

struct Observation {
  std::vector<float> state;    // [kStateSize]; entity slots in scene order, zero when unused
  std::vector<float> proprio;  // [kProprioSize]
  std::vector<uint8_t> agentview_rgb;    // [H*W*3], row 0 at the top; empty unless asked for
  std::vector<uint8_t> eye_in_hand_rgb;  // [H*W*3]
  int image_size = 0;
};

struct StepResult {
  int phase = 0;               // phase after the step (privileged; labels only)
  float phase_progress = 0;    // the task's privileged progress estimate in that phase
  bool success = false;
  bool done = false;           // success, or the step limit reached
};

class Renderer;
class Env;

// Where an episode stands beyond its mjData: the phase latch, the privileged progress, the
// outcome and the step count, and the initial state it started from. One struct, so that an
// environment and its snapshot (below) copy it whole.
struct EpisodeState {
  int phase = 0;
  float phase_progress = 0;
  bool success = false;
  int64_t steps = 0;
  int64_t init_state = -1;
};

// A copy of one environment's whole simulation state (its mjData, phase latch, step count),
// from which other environments of the same task continue bitwise as the original would
// (Env::save / Env::load): the episode runner restores a recorded frame once by replay and
// starts every other continuation of that frame from the copy. Move-only.
class EnvSnapshot {
 public:
  EnvSnapshot() = default;
  ~EnvSnapshot();
  EnvSnapshot(EnvSnapshot&& other) noexcept;
  EnvSnapshot& operator=(EnvSnapshot&& other) noexcept;
  EnvSnapshot(const EnvSnapshot&) = delete;
  EnvSnapshot& operator=(const EnvSnapshot&) = delete;
  bool empty() const { return data_ == nullptr; }

 private:
  friend class Env;
  mjData* data_ = nullptr;
  int64_t task_id_ = -1;
  EpisodeState episode_;
};

class Env {
 public:
  Env(std::shared_ptr<const Task> task, int64_t task_id, EnvOptions options = {});
  ~Env();
  Env(const Env&) = delete;
  Env& operator=(const Env&) = delete;

  // Starts an episode from initial state `init_state` (>= 0).
  void reset(int64_t init_state);
  // Frame `steps` of the episode that starts from `init_state` and applies `actions`
  // ([steps * kActionSize]): reset, then replay, bitwise the state a recording saw there
  // (phase latches and step count included; the step limit still counts from the start).
  // Observations are refreshed once, at the end. An episode that ends before `steps` is a
  // pace::Error.
  void restore(int64_t init_state, const float* actions, int64_t steps);
  // The current state into `snapshot` (its buffers made on first use), and back: load() puts
  // this environment where the saved one was, observation refreshed, so that the same actions
  // give bitwise the same trajectory. A snapshot of another task is a pace::Error.
  void save(EnvSnapshot& snapshot) const;
  void load(const EnvSnapshot& snapshot);
  // Applies a 7-D action (see geometry.h for units and clipping) over the fixed substeps.
  // A wrong size, NaN or Inf is a pace::Error; nothing is stepped then.
  StepResult step(const float* action, size_t size);
  StepResult step(const std::vector<float>& action) { return step(action.data(), action.size()); }

  const Observation& observation() const { return observation_; }
  int phase() const { return episode_.phase; }
  float phase_progress() const { return episode_.phase_progress; }
  bool success() const { return episode_.success; }
  bool done() const { return episode_.success || episode_.steps >= task_->step_limit(); }
  int64_t steps() const { return episode_.steps; }
  int64_t init_state() const { return episode_.init_state; }

  const Task& task() const { return *task_; }
  int64_t task_id() const { return task_id_; }
  const EnvOptions& options() const { return options_; }
  // Privileged access, for experts, tests and tools; never for a policy.
  const World& world() const { return *world_; }
  World& mutable_world() { return *world_; }
  const mjModel* model() const { return model_; }
  mjData* data() const { return data_; }
  const std::string& scene_xml() const { return xml_; }

  // Recomputes phase, success, progress and the observation from the current mjData, e.g.
  // after a test edits the state by hand (call mj_forward first).
  void refresh();
  // Renders one camera ("agentview" or "eye_in_hand") at `size` (1..kMaxRenderSize) into
  // rgb [size*size*3].
  void render(const std::string& camera, int size, std::vector<uint8_t>& rgb);

 private:
  void observe();
  bool observe_on_step_ = true;  // false while restore() replays
  std::shared_ptr<const Task> task_;
  int64_t task_id_;
  EnvOptions options_;
  std::string xml_;
  mjModel* model_ = nullptr;
  mjData* data_ = nullptr;
  std::unique_ptr<World> world_;
  std::unique_ptr<Renderer> renderer_;
  int renderer_size_ = 0;  // the largest picture renderer_'s buffer holds
  std::vector<int> finger_actuators_;
  int hand_mocap_ = -1;
  Observation observation_;
  EpisodeState episode_;
};

// Compiles MJCF text into a model; a compile error is a pace::Error naming MuJoCo's message.
mjModel* compile_mjcf(const std::string& xml);

}  // namespace pace::sim
