#pragma once
// Privileged access to a running scene: poses, joint positions, contacts, and the semantic
// predicates built on them (held, in basket, on plate, drawer open, knob on, ...). Tasks and
// experts read the world through this class; observations never contain its predicates.
#include <mujoco/mujoco.h>

#include <vector>

#include "sim/geometry.h"
#include "sim/scene.h"

namespace pace::sim {

class World {
 public:
  World(const mjModel* model, mjData* data, std::vector<Entity> entities);

  const mjModel* model() const { return model_; }
  mjData* data() const { return data_; }
  const std::vector<Entity>& entities() const { return entities_; }
  const Entity& entity(int index) const;

  // Gripper.
  Vec3 hand_pos() const;
  void hand_quat(double quat[4]) const;
  double finger_width() const;  // distance between the finger pads' inner faces
  Vec3 mocap_target() const;

  // Entities (pose of the entity's root body).
  Vec3 pos(int entity) const;
  void quat(int entity, double quat[4]) const;
  // Where the hand grasps a movable entity: the block centre, the pot's bail handle.
  Vec3 grasp_point(int entity) const;
  double bottom_z(int entity) const;  // lowest point of a movable entity (upright)
  double drawer_opening(int cabinet) const;
  double knob_angle(int stove) const;
  Vec3 handle_point(int cabinet) const;  // centre of the gap behind the drawer handle
  Vec3 knob_center(int stove) const;

  // Initial-state setters: call before mj_forward.
  void place_movable(int entity, const Vec3& pos, double yaw);
  void place_fixture(int entity, const Vec3& pos);
  void set_drawer_opening(int cabinet, double opening);
  void set_knob_angle(int stove, double angle);

  // Contacts, from the last mj_forward / mj_step.
  bool finger_touches(int side, int entity) const;  // side 0 left, 1 right
  bool touches_non_finger(int entity) const;        // table, fixtures, other objects
  bool touches_fingers(int entity) const { return finger_touches(0, entity) || finger_touches(1, entity); }
  // Held: pinched by both fingers and resting on nothing else.
  bool held(int entity) const;

  // Placement predicates (each also requires the object to be released).
  bool in_basket(int object, int basket) const;
  bool on_plate(int object, int plate) const;
  bool stacked_on(int object, int below) const;
  bool in_drawer(int object, int cabinet) const;
  bool on_burner(int pot, int stove) const;
  bool drawer_open(int cabinet) const { return drawer_opening(cabinet) > geom::kDrawerOpenAbove; }
  bool drawer_closed(int cabinet) const { return drawer_opening(cabinet) < geom::kDrawerClosedBelow; }
  bool knob_on(int stove) const { return knob_angle(stove) > geom::kKnobOnAbove; }

 private:
  int body_of(int entity) const { return body_ids_[static_cast<size_t>(entity)]; }
  const mjModel* model_;
  mjData* data_;
  std::vector<Entity> entities_;
  std::vector<int> body_ids_;      // root body per entity
  std::vector<int> joint_ids_;     // free joint (movable), slide (cabinet), hinge (stove), else -1
  std::vector<int> geom_owner_;    // per geom: entity index, -2 left finger, -3 right finger, -1 other
  int hand_body_ = -1, hand_mocap_ = -1, finger_joint_[2] = {-1, -1};
};

}  // namespace pace::sim
