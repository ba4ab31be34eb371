#include "sim/env.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <utility>

#include "core/error.h"
#include "sim/renderer.h"

namespace pace::sim {

mjModel* compile_mjcf(const std::string& xml) {
  auto vfs = std::make_unique<mjVFS>();
  mj_defaultVFS(vfs.get());
  if (mj_makeEmptyFileVFS(vfs.get(), "scene.xml", static_cast<int>(xml.size())) != 0) {
    throw Error("could not make MuJoCo's in-memory file for the scene");
  }
  const int index = mj_findFileVFS(vfs.get(), "scene.xml");
  std::memcpy(vfs->filedata[index], xml.data(), xml.size());
  char error[1000] = "";
  mjModel* model = mj_loadXML("scene.xml", vfs.get(), error, sizeof(error));
  mj_deleteVFS(vfs.get());
  if (!model) throw Error(std::string("MuJoCo could not compile the scene: ") + error);
  return model;
}

Env::Env(std::shared_ptr<const Task> task, int64_t task_id, EnvOptions options)
    : task_(std::move(task)), task_id_(task_id), options_(options) {
  if (!task_) throw Error("Env needs a task");
  if (options_.image_size < 8 || options_.image_size > 128) {
    throw Error("image size " + std::to_string(options_.image_size) + " is outside 8..128");
  }
  SceneBuilder scene;
  task_->build_scene(scene);
  xml_ = scene.xml(kMaxRenderSize);
  model_ = compile_mjcf(xml_);
  data_ = mj_makeData(model_);
  world_ = std::make_unique<World>(model_, data_, scene.entities());
  for (const char* name : {"finger_left", "finger_right"}) {
    finger_actuators_.push_back(mj_name2id(model_, mjOBJ_ACTUATOR, name));
  }
  hand_mocap_ = model_->body_mocapid[mj_name2id(model_, mjOBJ_BODY, "hand_target")];
  reset(0);
}

Env::~Env() {
  renderer_.reset();
  if (data_) mj_deleteData(data_);
  if (model_) mj_deleteModel(model_);
}

void Env::reset(int64_t init_state) {
  if (init_state < 0) throw Error("init_state must be >= 0, got " + std::to_string(init_state));
  mj_resetData(model_, data_);
  task_->set_initial_state(*world_, init_state);
  for (int a : finger_actuators_) data_->ctrl[a] = geom::kFingerOpen_m;
  const int left = mj_name2id(model_, mjOBJ_JOINT, "finger_left");
  const int right = mj_name2id(model_, mjOBJ_JOINT, "finger_right");
  data_->qpos[model_->jnt_qposadr[left]] = geom::kFingerOpen_m;
  data_->qpos[model_->jnt_qposadr[right]] = geom::kFingerOpen_m;
  mj_forward(model_, data_);
  episode_ = EpisodeState{};
  episode_.init_state = init_state;
  refresh();
}

void Env::restore(int64_t init_state, const float* actions, int64_t steps) {
  if (steps < 0) throw Error("cannot restore frame " + std::to_string(steps));
  reset(init_state);
  // Physics and phase latches only while replaying: rendering every frame would cost more
  // than the replay itself.
  observe_on_step_ = false;
  try {
    for (int64_t k = 0; k < steps; ++k) {
      if (done()) {
        throw Error("the episode from init state " + std::to_string(init_state) + " ends at step " +
                    std::to_string(k) + ", before frame " + std::to_string(steps));
      }
      step(actions + k * kActionSize, kActionSize);
    }
  } catch (...) {
    observe_on_step_ = true;
    throw;
  }
  observe_on_step_ = true;
  observe();
}

EnvSnapshot::~EnvSnapshot() {
  if (data_) mj_deleteData(data_);
}

EnvSnapshot::EnvSnapshot(EnvSnapshot&& other) noexcept { *this = std::move(other); }

EnvSnapshot& EnvSnapshot::operator=(EnvSnapshot&& other) noexcept {
  if (this == &other) return *this;
  if (data_) mj_deleteData(data_);
  data_ = std::exchange(other.data_, nullptr);
  task_id_ = other.task_id_;
  episode_ = other.episode_;
  return *this;
}

void Env::save(EnvSnapshot& snapshot) const {
  if (snapshot.data_ && (snapshot.data_->nbuffer != data_->nbuffer || snapshot.data_->nstack != data_->nstack)) {
    mj_deleteData(snapshot.data_);
    snapshot.data_ = nullptr;
  }
  if (!snapshot.data_) snapshot.data_ = mj_makeData(model_);
  // Every array of mjData (warm starts and contacts included), so stepping on is bitwise the same.
  mj_copyData(snapshot.data_, model_, data_);
  snapshot.task_id_ = task_id_;
  snapshot.episode_ = episode_;
}

void Env::load(const EnvSnapshot& snapshot) {
  if (snapshot.empty()) throw Error("cannot load an empty environment snapshot");
  if (snapshot.task_id_ != task_id_ || snapshot.data_->nbuffer != data_->nbuffer ||
      snapshot.data_->nstack != data_->nstack) {
    throw Error("an environment snapshot of task " + std::to_string(snapshot.task_id_) +
                " cannot be loaded into an environment of task " + std::to_string(task_id_));
  }
  mj_copyData(data_, model_, snapshot.data_);
  episode_ = snapshot.episode_;
  observe();
}

void Env::refresh() {
  EpisodeState& e = episode_;
  e.phase = task_->transition(*world_, e.phase);
  e.success = task_->success(*world_);
  if (e.success) e.phase = task_->num_phases() - 1;
  e.phase_progress = e.success ? 1.0f : task_->phase_progress(*world_, e.phase);
  if (observe_on_step_) observe();
}

StepResult Env::step(const float* action, size_t size) {
  if (size != static_cast<size_t>(kActionSize)) {
    throw Error("action has " + std::to_string(size) + " values, expected " + std::to_string(kActionSize));
  }
  for (size_t i = 0; i < size; ++i) {
    if (!std::isfinite(action[i])) throw Error("action value " + std::to_string(i) + " is NaN or Inf");
  }
  using namespace geom;
  double* mocap = data_->mocap_pos + 3 * hand_mocap_;
  const Vec3 hand = world_->hand_pos();
  Vec3 target;
  for (int i = 0; i < 3; ++i) {
    double d = std::clamp(static_cast<double>(action[i]), -kMaxDeltaPos_m, kMaxDeltaPos_m);
    target[static_cast<size_t>(i)] =
        std::clamp(mocap[i] + d, kWorkspaceLo[static_cast<size_t>(i)], kWorkspaceHi[static_cast<size_t>(i)]);
  }
  // A blocked hand must not let the target run away (that would store a huge spring force).
  Vec3 lead = sub(target, hand);
  const double lead_norm = norm(lead);
  if (lead_norm > kMaxMocapLead_m) {
    for (int i = 0; i < 3; ++i) target[static_cast<size_t>(i)] = hand[static_cast<size_t>(i)] + lead[static_cast<size_t>(i)] * kMaxMocapLead_m / lead_norm;
  }
  mju_copy3(mocap, target.data());
  double rot[3] = {action[3], action[4], action[5]};
  const double angle = mju_norm3(rot);
  if (angle > 1e-12) {
    double axis[3] = {rot[0] / angle, rot[1] / angle, rot[2] / angle}, dq[4], q[4];
    mju_axisAngle2Quat(dq, axis, std::min(angle, kMaxDeltaRot_rad));
    mju_mulQuat(q, dq, data_->mocap_quat + 4 * hand_mocap_);
    mju_normalize4(q);
    mju_copy4(data_->mocap_quat + 4 * hand_mocap_, q);
  }
  const double grip = std::clamp(static_cast<double>(action[6]), -1.0, 1.0);
  for (int a : finger_actuators_) {
    data_->ctrl[a] = kFingerOpen_m + (kFingerClosedTarget_m - kFingerOpen_m) * (grip + 1.0) / 2.0;
  }
  for (int s = 0; s < kSubsteps; ++s) mj_step(model_, data_);
  ++episode_.steps;
  refresh();
  return {episode_.phase, episode_.phase_progress, episode_.success, done()};
}

void Env::observe() {
  Observation& o = observation_;
  if (options_.state) {
    o.proprio.assign(kProprioSize, 0.0f);
    const Vec3 hand = world_->hand_pos();
    double q[4];
    world_->hand_quat(q);
    for (int i = 0; i < 3; ++i) o.proprio[static_cast<size_t>(i)] = static_cast<float>(hand[static_cast<size_t>(i)]);
    for (int i = 0; i < 4; ++i) o.proprio[static_cast<size_t>(3 + i)] = static_cast<float>(q[i]);
    o.proprio[7] = static_cast<float>(world_->finger_width());
    o.state.assign(kStateSize, 0.0f);
    std::copy(o.proprio.begin(), o.proprio.end(), o.state.begin());
    const auto& entities = world_->entities();
    bool drawer_done = false, knob_done = false;
    for (size_t e = 0; e < entities.size(); ++e) {
      const Vec3 p = world_->pos(static_cast<int>(e));
      world_->quat(static_cast<int>(e), q);
      float* slot = o.state.data() + kProprioSize + 7 * e;
      for (int i = 0; i < 3; ++i) slot[i] = static_cast<float>(p[static_cast<size_t>(i)]);
      for (int i = 0; i < 4; ++i) slot[3 + i] = static_cast<float>(q[i]);
      if (entities[e].kind == EntityKind::kCabinet && !drawer_done) {
        o.state[kStateSize - 2] = static_cast<float>(world_->drawer_opening(static_cast<int>(e)));
        drawer_done = true;
      }
      if (entities[e].kind == EntityKind::kStove && !knob_done) {
        o.state[kStateSize - 1] = static_cast<float>(world_->knob_angle(static_cast<int>(e)));
        knob_done = true;
      }
    }
  }
  o.image_size = (options_.agentview_rgb || options_.eye_in_hand_rgb) ? options_.image_size : 0;
  if (options_.agentview_rgb) render("agentview", options_.image_size, o.agentview_rgb);
  if (options_.eye_in_hand_rgb) render("eye_in_hand", options_.image_size, o.eye_in_hand_rgb);
}

void Env::render(const std::string& camera, int size, std::vector<uint8_t>& rgb) {
  // Observation-sized buffers unless a bigger picture is asked for: a 512x512 software
  // framebuffer per environment would cost memory for nothing during collection.
  const int needed = size <= 128 ? 128 : kMaxRenderSize;
  if (!renderer_ || renderer_size_ < needed) {
    renderer_.reset();
    renderer_ = std::make_unique<Renderer>(model_, needed);
    renderer_size_ = needed;
  }
  renderer_->render(model_, data_, camera, size, rgb);
}

}  // namespace pace::sim
