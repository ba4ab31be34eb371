#include "sim/world.h"

#include <cmath>

#include "core/error.h"

namespace pace::sim {

namespace {
int require_id(const mjModel* m, mjtObj type, const std::string& name) {
  int id = mj_name2id(m, type, name.c_str());
  if (id < 0) throw Error("scene has no MuJoCo object named '" + name + "'");
  return id;
}
}  // namespace

World::World(const mjModel* model, mjData* data, std::vector<Entity> entities)
    : model_(model), data_(data), entities_(std::move(entities)) {
  hand_body_ = require_id(model_, mjOBJ_BODY, "hand");
  hand_mocap_ = model_->body_mocapid[require_id(model_, mjOBJ_BODY, "hand_target")];
  finger_joint_[0] = require_id(model_, mjOBJ_JOINT, "finger_left");
  finger_joint_[1] = require_id(model_, mjOBJ_JOINT, "finger_right");
  const int left_body = require_id(model_, mjOBJ_BODY, "finger_left");
  const int right_body = require_id(model_, mjOBJ_BODY, "finger_right");
  for (const auto& e : entities_) {
    body_ids_.push_back(require_id(model_, mjOBJ_BODY, e.name));
    int joint = -1;
    if (e.movable()) joint = require_id(model_, mjOBJ_JOINT, e.name + "_free");
    if (e.kind == EntityKind::kCabinet) joint = require_id(model_, mjOBJ_JOINT, e.name + "_slide");
    if (e.kind == EntityKind::kStove) joint = require_id(model_, mjOBJ_JOINT, e.name + "_knob");
    joint_ids_.push_back(joint);
  }
  geom_owner_.assign(static_cast<size_t>(model_->ngeom), -1);
  for (int g = 0; g < model_->ngeom; ++g) {
    int body = model_->geom_bodyid[g];
    if (body == left_body) geom_owner_[g] = -2;
    if (body == right_body) geom_owner_[g] = -3;
    // Walk up to a child of the world: that root body names the entity.
    while (body > 0 && model_->body_parentid[body] != 0) body = model_->body_parentid[body];
    for (size_t i = 0; i < body_ids_.size(); ++i) {
      if (body_ids_[i] == body) geom_owner_[g] = static_cast<int>(i);
    }
  }
}

const Entity& World::entity(int index) const {
  if (index < 0 || index >= static_cast<int>(entities_.size())) {
    throw Error("entity index " + std::to_string(index) + " out of range");
  }
  return entities_[static_cast<size_t>(index)];
}

Vec3 World::hand_pos() const {
  const double* p = data_->xpos + 3 * hand_body_;
  return {p[0], p[1], p[2]};
}
void World::hand_quat(double q[4]) const { mju_copy4(q, data_->xquat + 4 * hand_body_); }
double World::finger_width() const {
  return data_->qpos[model_->jnt_qposadr[finger_joint_[0]]] + data_->qpos[model_->jnt_qposadr[finger_joint_[1]]];
}
Vec3 World::mocap_target() const {
  const double* p = data_->mocap_pos + 3 * hand_mocap_;
  return {p[0], p[1], p[2]};
}

Vec3 World::pos(int entity) const {
  const double* p = data_->xpos + 3 * body_of(entity);
  return {p[0], p[1], p[2]};
}
void World::quat(int entity, double q[4]) const { mju_copy4(q, data_->xquat + 4 * body_of(entity)); }

Vec3 World::grasp_point(int entity) const {
  if (this->entity(entity).kind == EntityKind::kPot) {
    double local[3] = {0, 0, geom::kPotBarZ}, world[3];
    mju_rotVecMat(world, local, data_->xmat + 9 * body_of(entity));
    return add(pos(entity), {world[0], world[1], world[2]});
  }
  return pos(entity);
}

double World::bottom_z(int entity) const {
  // Block origins are at their centre, the pot's at its bottom face.
  return pos(entity)[2] - (this->entity(entity).kind == EntityKind::kBlock ? geom::kBlockHalf : 0.0);
}

double World::drawer_opening(int cabinet) const {
  return data_->qpos[model_->jnt_qposadr[joint_ids_[static_cast<size_t>(cabinet)]]];
}
double World::knob_angle(int stove) const {
  return data_->qpos[model_->jnt_qposadr[joint_ids_[static_cast<size_t>(stove)]]];
}
Vec3 World::handle_point(int cabinet) const {
  Vec3 c = pos(cabinet);
  return {c[0] + drawer_opening(cabinet) + geom::kHandleGapX, c[1], geom::kHandleZ};
}
Vec3 World::knob_center(int stove) const {
  Vec3 s = pos(stove);
  return {s[0] + geom::kKnobX, s[1] + geom::kKnobY, 0.0};
}

void World::place_movable(int entity, const Vec3& p, double yaw) {
  const int adr = model_->jnt_qposadr[joint_ids_[static_cast<size_t>(entity)]];
  double* q = data_->qpos + adr;
  q[0] = p[0];
  q[1] = p[1];
  q[2] = p[2];
  q[3] = std::cos(yaw / 2);
  q[4] = 0;
  q[5] = 0;
  q[6] = std::sin(yaw / 2);
}
void World::place_fixture(int entity, const Vec3& p) {
  const int mocap = model_->body_mocapid[body_of(entity)];
  mju_copy3(data_->mocap_pos + 3 * mocap, p.data());
}
void World::set_drawer_opening(int cabinet, double opening) {
  data_->qpos[model_->jnt_qposadr[joint_ids_[static_cast<size_t>(cabinet)]]] = opening;
}
void World::set_knob_angle(int stove, double angle) {
  data_->qpos[model_->jnt_qposadr[joint_ids_[static_cast<size_t>(stove)]]] = angle;
}

bool World::finger_touches(int side, int entity) const {
  const int finger = side == 0 ? -2 : -3;
  for (int i = 0; i < data_->ncon; ++i) {
    const mjContact& c = data_->contact[i];
    int a = geom_owner_[c.geom1], b = geom_owner_[c.geom2];
    if ((a == finger && b == entity) || (b == finger && a == entity)) return true;
  }
  return false;
}

bool World::touches_non_finger(int entity) const {
  for (int i = 0; i < data_->ncon; ++i) {
    const mjContact& c = data_->contact[i];
    int a = geom_owner_[c.geom1], b = geom_owner_[c.geom2];
    if (a == entity && b != -2 && b != -3 && b != entity) return true;
    if (b == entity && a != -2 && a != -3 && a != entity) return true;
  }
  return false;
}

bool World::held(int entity) const {
  return finger_touches(0, entity) && finger_touches(1, entity) && !touches_non_finger(entity);
}

bool World::in_basket(int object, int basket) const {
  Vec3 d = sub(pos(object), pos(basket));
  const double lim = geom::kBasketInnerHalf;
  return std::abs(d[0]) < lim && std::abs(d[1]) < lim && bottom_z(object) < pos(basket)[2] + 0.03 &&
         !touches_fingers(object);
}

bool World::on_plate(int object, int plate) const {
  Vec3 d = sub(pos(object), pos(plate));
  return norm_xy(d) < geom::kPlateRadius - 0.01 && bottom_z(object) < pos(plate)[2] + geom::kPlateTop + 0.01 &&
         bottom_z(object) > pos(plate)[2] && !touches_fingers(object);
}

bool World::stacked_on(int object, int below) const {
  Vec3 d = sub(pos(object), pos(below));
  return std::abs(d[0]) < 0.7 * geom::kBlockHalf && std::abs(d[1]) < 0.7 * geom::kBlockHalf &&
         std::abs(d[2] - 2 * geom::kBlockHalf) < 0.008 && !touches_fingers(object) && !touches_fingers(below);
}

bool World::in_drawer(int object, int cabinet) const {
  Vec3 tray = pos(cabinet);
  tray[0] += drawer_opening(cabinet);
  Vec3 d = sub(pos(object), tray);
  const double lim = geom::kTrayInnerHalf;
  return std::abs(d[0]) < lim && std::abs(d[1]) < lim && bottom_z(object) < geom::kTrayFloorTop + 0.02 &&
         !touches_fingers(object);
}

bool World::on_burner(int pot, int stove) const {
  Vec3 d = sub(pos(pot), pos(stove));
  return norm_xy(d) < 0.035 && std::abs(bottom_z(pot) - geom::kStoveTop) < 0.01 && !touches_fingers(pot);
}

}  // namespace pace::sim
