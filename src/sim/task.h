#pragma once
// A task of the embedded benchmark (mujoco_mpc style: a small base class with a few hooks,
// one folder per task under sim/tasks/, one registry function in sim/tasks/tasks.h).
//
// A task is a sequence of subgoals, one per semantic phase. Each subgoal is closed by a
// privileged predicate; the phase at any step is decided by transition(), the analogue of
// mujoco_mpc's TransitionLocked. The generic scripted expert (sim/expert.h) knows how to
// reach every kind of subgoal, so a task usually only lists its scene, layouts and subgoals.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "sim/scene.h"
#include "sim/world.h"

namespace pace::sim {

enum class SubgoalKind {
  kGrasp,          // object: lift it in the gripper
  kPlaceInBasket,  // object into target basket
  kPlaceOnPlate,   // object onto target plate
  kStackOn,        // object onto target block
  kPlaceInDrawer,  // object into target cabinet's open tray
  kPlaceOnBurner,  // object (the pot) onto target stove's burner
  kOpenDrawer,     // target cabinet
  kCloseDrawer,    // target cabinet
  kTurnOnKnob,     // target stove
};

struct Subgoal {
  SubgoalKind kind;
  int object = -1;  // entity index of the object moved, -1 none
  int target = -1;  // entity index of the fixture or block it goes to
  std::string name;  // phase name, e.g. "grasp red block"
  Vec3 offset{0, 0, 0};  // placements: where in the target (two blocks share a basket)
};

// Whether a subgoal's predicate must still hold at the end for success (placements, the
// knob) or is only a step along the way (a grasp, a drawer opened to be closed later).
bool subgoal_persists(const std::vector<Subgoal>& subgoals, size_t index);

class Expert;
struct ExpertSettings;

class Task {
 public:
  virtual ~Task() = default;

  virtual std::string name() const = 0;
  virtual std::string instruction() const = 0;
  virtual int64_t step_limit() const { return 520; }  // LIBERO-10 evaluations use about 520
  // Adds the task's entities (the table and gripper are always there).
  virtual void build_scene(SceneBuilder& scene) const = 0;
  // Layout of initial state `init_state` (any index >= 0; the same index, the same layout).
  // Entity poses and joint positions only; the Env resets everything else.
  virtual void set_initial_state(World& world, int64_t init_state) const = 0;
  // One subgoal per phase, in order; 3 to 5 of them.
  virtual std::vector<Subgoal> subgoals() const = 0;

  // Hooks with generic defaults.
  virtual bool subgoal_done(const World& world, const Subgoal& subgoal) const;
  // Phase after a step, given the phase before it: advances past closed subgoals and
  // returns to a grasp when its object slipped before being placed.
  virtual int transition(const World& world, int phase) const;
  virtual bool success(const World& world) const;
  // Privileged progress estimate within `phase`, in [0, 1] (the stand-in for the paper's
  // VLM estimate on failed episodes): remaining distance to the phase's goal, mapped.
  virtual float phase_progress(const World& world, int phase) const;
  virtual std::unique_ptr<Expert> make_expert(const ExpertSettings& settings, uint64_t seed) const;

  int num_phases() const { return static_cast<int>(subgoals().size()); }
  std::vector<std::string> phase_names() const;
};

// Where the object's origin rests once the subgoal is reached (placements only).
Vec3 placement_point(const World& world, const Subgoal& subgoal);

// Deterministic jitter for layouts: uniform in [-1, 1], from (task, init_state, slot).
double layout_jitter(const std::string& task_name, int64_t init_state, int slot);

}  // namespace pace::sim
