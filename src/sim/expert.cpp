#include "sim/expert.h"

#include <algorithm>
#include <cmath>

namespace pace::sim {

namespace {
constexpr double kTol = 0.006;
double sq(double v) { return v * v; }
bool reached(const Vec3& a, const Vec3& b, double tol = kTol) {
  return std::abs(a[0] - b[0]) < tol && std::abs(a[1] - b[1]) < tol && std::abs(a[2] - b[2]) < tol;
}
}  // namespace

Expert::Expert(const Task& task, ExpertSettings settings, uint64_t seed)
    : task_(task), subgoals_(task.subgoals()), settings_(settings), rng_(seed) {}

void Expert::enter_phase(int phase) {
  phase_ = phase;
  stage_ = 0;
  counter_ = 0;
  slip_at_ = -1;
  slip_left_ = 0;
  last_progress_ = -1;
  const double n = settings_.noise;
  place_offset_ = {0, 0, 0};
  if (n > 0) {
    place_offset_ = {rng_.normal(0, n * settings_.place_error_m), rng_.normal(0, n * settings_.place_error_m), 0};
    if (rng_.bernoulli(std::min(1.0, n * settings_.slip_prob))) slip_at_ = static_cast<int>(rng_.integer(3, 15));
  }
}

Expert::Command Expert::grasp(const World& w, const Subgoal& g) {
  const Vec3 hand = w.hand_pos();
  const Vec3 pose = add(w.grasp_point(g.object), {0, 0, geom::kGraspHeight});
  const bool pinched = w.finger_touches(0, g.object) && w.finger_touches(1, g.object);
  switch (stage_) {
    case 0:  // approach above, then descend with the fingers open
      if (reached(hand, pose) && w.finger_width() > 0.07) {
        stage_ = 1;
        counter_ = 0;
      }
      return {pose, -1.0, true};
    case 1:  // close and let the grip settle
      if (++counter_ >= 8) stage_ = pinched ? 2 : 3, counter_ = 0;
      return {pose, 1.0, false};
    case 2:  // lift: the phase ends once the object hangs in the gripper
      if (!pinched) stage_ = 3, counter_ = 0;
      return {{pose[0], pose[1], geom::kTravelHeight}, 1.0, false};
    default:  // missed: open, back off upwards, try again
      if (++counter_ >= 6) stage_ = 0;
      return {{hand[0], hand[1], std::max(hand[2], pose[2] + 0.05)}, -1.0, false};
  }
}

Expert::Command Expert::place(const World& w, const Subgoal& g) {
  const Vec3 hand = w.hand_pos();
  const Vec3 obj = w.pos(g.object);
  const Vec3 rest = add(placement_point(w, g), place_offset_);
  // Release a little above the resting pose; the hand keeps its offset to the object.
  const double clearance = g.kind == SubgoalKind::kStackOn ? 0.008 : 0.012;
  const Vec3 target = add(add(rest, {0, 0, clearance}), sub(hand, obj));
  switch (stage_) {
    case 0: {  // carry
      double grip = 1.0;
      ++counter_;
      if (slip_at_ >= 0 && counter_ >= slip_at_ && slip_left_ == 0) slip_left_ = 4, slip_at_ = -1;
      if (slip_left_ > 0) --slip_left_, grip = -1.0;
      if (reached(hand, target)) stage_ = 1, counter_ = 0;
      return {target, grip, true};
    }
    case 1:  // open, and wait until the fingers are clear of the object
      if (++counter_ >= 6 && (w.finger_width() > 0.07 || counter_ >= 20)) stage_ = 2, counter_ = 0;
      return {target, -1.0, false};
    default:  // back off upwards
      return {{hand[0], hand[1], std::min(geom::kTravelHeight, hand[2] + 0.1)}, -1.0, false};
  }
}

Expert::Command Expert::drawer(const World& w, const Subgoal& g, bool open) {
  const Vec3 hand = w.hand_pos();
  const Vec3 h = w.handle_point(g.target);
  const double z = h[2] + geom::kGraspHeight - 0.003;
  // Opening hooks the closed fingers into the gap behind the bar; closing pushes the bar.
  const double approach_x = open ? h[0] : h[0] + 0.052;
  switch (stage_) {
    case 0:
      if (reached(hand, {approach_x, h[1], z})) stage_ = 1, counter_ = 0;
      return {{approach_x, h[1], z}, 1.0, true};
    case 1: {
      const double q = w.drawer_opening(g.target);
      if (open ? q > geom::kTrayOpenMax - 0.01 : q < 0.003) stage_ = 2;
      // Stalled (the hand slipped off the handle): approach again.
      if (++counter_ % 20 == 0) {
        if (std::abs(q - last_progress_) < 0.005) stage_ = 0;
        last_progress_ = q;
      }
      return {{open ? h[0] + 0.03 : h[0] + 0.01, h[1], z}, 1.0, false};
    }
    default:
      return {{hand[0], hand[1], std::min(geom::kTravelHeight, hand[2] + 0.1)}, 1.0, false};
  }
}

Expert::Command Expert::knob(const World& w, const Subgoal& g) {
  const Vec3 hand = w.hand_pos();
  const Vec3 c = w.knob_center(g.target);
  const double theta = w.knob_angle(g.target);
  const double r = 0.035, z = geom::kLeverZ - 0.005 - geom::kFingerCenterZ + geom::kFingerHalfZ;
  auto at = [&](double phi, double behind) {
    return Vec3{c[0] + r * std::sin(phi) - behind * std::cos(phi), c[1] - r * std::cos(phi) - behind * std::sin(phi),
                z};
  };
  switch (stage_) {
    case 0: {
      const Vec3 start = at(theta, 0.03);
      if (reached(hand, start)) stage_ = 1, counter_ = 0, last_progress_ = theta;
      return {start, 1.0, true};
    }
    case 1:
      if (theta > geom::kKnobOnAbove + 0.25) stage_ = 2;
      if (++counter_ % 20 == 0) {
        if (theta - last_progress_ < 0.02) stage_ = 0;
        last_progress_ = theta;
      }
      return {at(theta + 0.35, 0.015), 1.0, false};
    default:
      return {{hand[0], hand[1], std::min(geom::kTravelHeight, hand[2] + 0.1)}, 1.0, false};
  }
}

std::vector<float> Expert::act(const World& w, int phase) {
  if (phase != phase_) enter_phase(phase);
  const Subgoal& g = subgoals_[static_cast<size_t>(std::clamp(phase, 0, static_cast<int>(subgoals_.size()) - 1))];
  Command cmd{};
  switch (g.kind) {
    case SubgoalKind::kGrasp: cmd = grasp(w, g); break;
    case SubgoalKind::kOpenDrawer: cmd = drawer(w, g, true); break;
    case SubgoalKind::kCloseDrawer: cmd = drawer(w, g, false); break;
    case SubgoalKind::kTurnOnKnob: cmd = knob(w, g); break;
    default: cmd = place(w, g); break;
  }
  const Vec3 hand = w.hand_pos();
  Vec3 waypoint = cmd.target;
  if (cmd.safe_route) {
    const double exy = std::sqrt(sq(cmd.target[0] - hand[0]) + sq(cmd.target[1] - hand[1]));
    if (exy > 0.02) {
      waypoint = hand[2] < geom::kTravelHeight - 0.03 ? Vec3{hand[0], hand[1], geom::kTravelHeight}
                                                      : Vec3{cmd.target[0], cmd.target[1], geom::kTravelHeight};
    }
  }
  std::vector<float> action(7, 0.0f);
  for (int i = 0; i < 3; ++i) {
    double d = std::clamp(waypoint[static_cast<size_t>(i)] - hand[static_cast<size_t>(i)], -geom::kMaxDeltaPos_m,
                          geom::kMaxDeltaPos_m);
    if (settings_.noise > 0) d += rng_.normal(0, settings_.noise * settings_.action_noise_m);
    action[static_cast<size_t>(i)] = static_cast<float>(d);
  }
  // Keep the hand upright: rotate by the inverse of its current orientation.
  double q[4];
  w.hand_quat(q);
  if (q[0] < 0) for (double& v : q) v = -v;
  const double s = std::sqrt(sq(q[1]) + sq(q[2]) + sq(q[3]));
  if (s > 1e-9) {
    const double angle = 2 * std::atan2(s, q[0]);
    for (int i = 0; i < 3; ++i) action[static_cast<size_t>(3 + i)] = static_cast<float>(-angle * q[1 + i] / s);
  }
  action[6] = static_cast<float>(cmd.gripper);
  if (settings_.noise > 0) {
    if (hesitation_left_ == 0 && rng_.bernoulli(settings_.noise * settings_.hesitation_prob)) {
      hesitation_left_ = static_cast<int>(rng_.integer(3, settings_.hesitation_max_steps));
    }
    if (hesitation_left_ > 0) {
      --hesitation_left_;
      for (int i = 0; i < 6; ++i) action[static_cast<size_t>(i)] = 0.0f;
    }
  }
  return action;
}

}  // namespace pace::sim
