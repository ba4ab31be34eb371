#include "sim/task.h"

#include <algorithm>

#include "core/error.h"
#include "core/rng.h"
#include "sim/expert.h"

namespace pace::sim {

namespace {
float clamp01(double v) { return static_cast<float>(std::clamp(v, 0.0, 1.0)); }
bool is_placement(SubgoalKind k) {
  return k == SubgoalKind::kPlaceInBasket || k == SubgoalKind::kPlaceOnPlate || k == SubgoalKind::kStackOn ||
         k == SubgoalKind::kPlaceInDrawer || k == SubgoalKind::kPlaceOnBurner;
}
}  // namespace

bool subgoal_persists(const std::vector<Subgoal>& subgoals, size_t index) {
  const SubgoalKind k = subgoals[index].kind;
  if (is_placement(k) || k == SubgoalKind::kTurnOnKnob) return true;
  return index + 1 == subgoals.size();
}

Vec3 placement_point(const World& world, const Subgoal& g) {
  using namespace geom;
  const double half = world.entity(g.object).kind == EntityKind::kBlock ? kBlockHalf : 0.0;
  Vec3 t = add(world.pos(g.target), g.offset);
  switch (g.kind) {
    case SubgoalKind::kPlaceInBasket: return {t[0], t[1], t[2] + kBasketFloorTop + half};
    case SubgoalKind::kPlaceOnPlate: return {t[0], t[1], t[2] + kPlateTop + half};
    case SubgoalKind::kStackOn: return {t[0], t[1], t[2] + kBlockHalf + half};
    case SubgoalKind::kPlaceInDrawer:
      return {t[0] + world.drawer_opening(g.target) + 0.035, t[1], kTrayFloorTop + half};
    case SubgoalKind::kPlaceOnBurner: return {t[0], t[1], kStoveTop + half};
    default: throw Error("placement_point asked for a subgoal that places nothing: " + g.name);
  }
}

bool Task::subgoal_done(const World& w, const Subgoal& g) const {
  switch (g.kind) {
    case SubgoalKind::kGrasp: return w.held(g.object);
    case SubgoalKind::kPlaceInBasket: return w.in_basket(g.object, g.target);
    case SubgoalKind::kPlaceOnPlate: return w.on_plate(g.object, g.target);
    case SubgoalKind::kStackOn: return w.stacked_on(g.object, g.target);
    case SubgoalKind::kPlaceInDrawer: return w.in_drawer(g.object, g.target);
    case SubgoalKind::kPlaceOnBurner: return w.on_burner(g.object, g.target);
    case SubgoalKind::kOpenDrawer: return w.drawer_open(g.target);
    case SubgoalKind::kCloseDrawer: return w.drawer_closed(g.target);
    case SubgoalKind::kTurnOnKnob: return w.knob_on(g.target);
  }
  return false;
}

int Task::transition(const World& world, int phase) const {
  const std::vector<Subgoal> goals = subgoals();
  const int last = static_cast<int>(goals.size()) - 1;
  int p = std::clamp(phase, 0, last);
  while (p < last && subgoal_done(world, goals[static_cast<size_t>(p)])) ++p;
  // A slip: the object of the grasp before this placement has come to rest somewhere
  // other than its goal, out of the gripper (while it falls, it may still land there).
  if (p > 0 && goals[static_cast<size_t>(p - 1)].kind == SubgoalKind::kGrasp &&
      is_placement(goals[static_cast<size_t>(p)].kind)) {
    const int object = goals[static_cast<size_t>(p)].object;
    if (!world.touches_fingers(object) && world.touches_non_finger(object) &&
        !subgoal_done(world, goals[static_cast<size_t>(p)])) {
      --p;
    }
  }
  return p;
}

bool Task::success(const World& world) const {
  const std::vector<Subgoal> goals = subgoals();
  for (size_t i = 0; i < goals.size(); ++i) {
    if (subgoal_persists(goals, i) && !subgoal_done(world, goals[i])) return false;
  }
  return true;
}

float Task::phase_progress(const World& w, int phase) const {
  const std::vector<Subgoal> goals = subgoals();
  const Subgoal& g = goals[static_cast<size_t>(std::clamp(phase, 0, static_cast<int>(goals.size()) - 1))];
  switch (g.kind) {
    case SubgoalKind::kGrasp: {
      Vec3 pose = add(w.grasp_point(g.object), {0, 0, geom::kGraspHeight});
      double reach = clamp01(1.0 - norm(sub(pose, w.hand_pos())) / 0.35);
      double pinch = (w.finger_touches(0, g.object) ? 0.1 : 0.0) + (w.finger_touches(1, g.object) ? 0.1 : 0.0);
      return clamp01(0.8 * reach + pinch);
    }
    case SubgoalKind::kOpenDrawer: return clamp01(w.drawer_opening(g.target) / geom::kDrawerOpenAbove);
    case SubgoalKind::kCloseDrawer:
      return clamp01(1.0 - (w.drawer_opening(g.target) - geom::kDrawerClosedBelow) /
                               (geom::kTrayOpenMax - geom::kDrawerClosedBelow));
    case SubgoalKind::kTurnOnKnob: return clamp01(w.knob_angle(g.target) / geom::kKnobOnAbove);
    default: {
      double d = norm(sub(w.pos(g.object), placement_point(w, g)));
      return clamp01(1.0 - d / 0.4);
    }
  }
}

std::unique_ptr<Expert> Task::make_expert(const ExpertSettings& settings, uint64_t seed) const {
  return std::make_unique<Expert>(*this, settings, seed);
}

std::vector<std::string> Task::phase_names() const {
  std::vector<std::string> names;
  for (const auto& g : subgoals()) names.push_back(g.name);
  return names;
}

double layout_jitter(const std::string& task_name, int64_t init_state, int slot) {
  // FNV-1a of the name (std::hash differs between standard libraries), then SplitMix64.
  uint64_t h = 1469598103934665603ULL;
  for (unsigned char c : task_name) h = (h ^ c) * 1099511628211ULL;
  uint64_t bits = Rng::mix(h ^ Rng::mix(static_cast<uint64_t>(init_state) * 64 + static_cast<uint64_t>(slot)));
  return static_cast<double>(bits >> 11) * (2.0 / 9007199254740992.0) - 1.0;
}

}  // namespace pace::sim
