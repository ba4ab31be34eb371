#include "sim/scene.h"

#include <cstdio>
#include <sstream>

#include "core/error.h"
#include "sim/geometry.h"

namespace pace::sim {

namespace {

std::string rgba_str(const Rgba& c) {
  char buf[96];
  std::snprintf(buf, sizeof(buf), "%.3f %.3f %.3f %.3f", c[0], c[1], c[2], c[3]);
  return buf;
}

// One box geom: name prefix, centre, half sizes, class and colour.
std::string box(const std::string& name, double x, double y, double z, double hx, double hy, double hz,
                const std::string& cls, const std::string& rgba, const std::string& extra = "") {
  char buf[512];
  std::snprintf(buf, sizeof(buf),
                "<geom name=\"%s\" type=\"box\" class=\"%s\" pos=\"%.4f %.4f %.4f\" size=\"%.4f %.4f %.4f\" "
                "rgba=\"%s\" %s/>\n",
                name.c_str(), cls.c_str(), x, y, z, hx, hy, hz, rgba.c_str(), extra.c_str());
  return buf;
}

void emit_block(std::ostringstream& out, const Entity& e) {
  using namespace geom;
  out << "<body name=\"" << e.name << "\" pos=\"0 0 " << kBlockHalf << "\">\n<freejoint name=\"" << e.name
      << "_free\"/>\n"
      << box(e.name + "_geom", 0, 0, 0, kBlockHalf, kBlockHalf, kBlockHalf, "dyn", rgba_str(e.rgba), "mass=\"0.05\"")
      << "</body>\n";
}

void emit_basket(std::ostringstream& out, const Entity& e) {
  using namespace geom;
  const std::string c = rgba_str(e.rgba);
  const double h = kBasketHeight / 2, o = kBasketInnerHalf + kBasketWall / 2, w = kBasketWall / 2;
  const double span = kBasketInnerHalf + kBasketWall;
  out << "<body name=\"" << e.name << "\" mocap=\"true\">\n"
      << box(e.name + "_floor", 0, 0, kBasketFloorTop / 2, span, span, kBasketFloorTop / 2, "fixture", c)
      << box(e.name + "_wall_px", o, 0, h, w, span, h, "fixture", c)
      << box(e.name + "_wall_nx", -o, 0, h, w, span, h, "fixture", c)
      << box(e.name + "_wall_py", 0, o, h, span, w, h, "fixture", c)
      << box(e.name + "_wall_ny", 0, -o, h, span, w, h, "fixture", c) << "</body>\n";
}

void emit_plate(std::ostringstream& out, const Entity& e) {
  using namespace geom;
  out << "<body name=\"" << e.name << "\" mocap=\"true\">\n<geom name=\"" << e.name
      << "_geom\" type=\"cylinder\" class=\"fixture\" pos=\"0 0 " << kPlateTop / 2 << "\" size=\"" << kPlateRadius
      << " " << kPlateTop / 2 << "\" rgba=\"" << rgba_str(e.rgba) << "\"/>\n</body>\n";
}

void emit_cabinet(std::ostringstream& out, const Entity& e) {
  using namespace geom;
  const std::string wood = "0.55 0.38 0.22 1", tray = "0.7 0.55 0.35 1", metal = "0.3 0.3 0.32 1";
  out << "<body name=\"" << e.name << "\" mocap=\"true\">\n"
      << box(e.name + "_bottom", 0, 0, 0.005, 0.1, 0.1, 0.005, "fixture", wood)
      << box(e.name + "_side_py", 0, 0.105, 0.045, 0.1, 0.005, 0.045, "fixture", wood)
      << box(e.name + "_side_ny", 0, -0.105, 0.045, 0.1, 0.005, 0.045, "fixture", wood)
      << box(e.name + "_back", -0.105, 0, 0.045, 0.005, 0.11, 0.045, "fixture", wood)
      << box(e.name + "_top", -0.01, 0, 0.085, 0.1, 0.11, 0.005, "fixture", wood);
  // The tray: floor top at kTrayFloorTop, walls up to kTrayWallTop, handle bar in front.
  const double wall_h = (kTrayWallTop - kTrayFloorTop) / 2, wall_z = (kTrayWallTop + kTrayFloorTop) / 2;
  const double o = kTrayInnerHalf + 0.004, span = kTrayInnerHalf + 0.008;
  out << "<body name=\"" << e.name << "_tray\" pos=\"0 0 0\">\n"
      << "<joint name=\"" << e.name << "_slide\" type=\"slide\" axis=\"1 0 0\" range=\"0 " << kTrayOpenMax
      << "\" damping=\"2\" frictionloss=\"0.3\" armature=\"0.05\"/>\n"
      << box(e.name + "_tray_floor", 0, 0, 0.016, span, span, 0.004, "fixture", tray, "mass=\"0.2\"")
      << box(e.name + "_tray_front", o, 0, wall_z, 0.004, span, wall_h, "fixture", tray, "mass=\"0.03\"")
      << box(e.name + "_tray_back", -o, 0, wall_z, 0.004, span, wall_h, "fixture", tray, "mass=\"0.03\"")
      << box(e.name + "_tray_py", 0, o, wall_z, span, 0.004, wall_h, "fixture", tray, "mass=\"0.03\"")
      << box(e.name + "_tray_ny", 0, -o, wall_z, span, 0.004, wall_h, "fixture", tray, "mass=\"0.03\"")
      << box(e.name + "_handle_bar", kHandleBarX, 0, kHandleZ, 0.005, 0.045, 0.006, "fixture", metal, "mass=\"0.01\"")
      << box(e.name + "_handle_py", (kHandleBarX + o) / 2, 0.04, kHandleZ, (kHandleBarX - o) / 2, 0.004, 0.006,
             "fixture", metal, "mass=\"0.01\"")
      << box(e.name + "_handle_ny", (kHandleBarX + o) / 2, -0.04, kHandleZ, (kHandleBarX - o) / 2, 0.004, 0.006,
             "fixture", metal, "mass=\"0.01\"")
      << "</body>\n</body>\n";
}

void emit_stove(std::ostringstream& out, const Entity& e) {
  using namespace geom;
  out << "<body name=\"" << e.name << "\" mocap=\"true\">\n"
      << box(e.name + "_base", 0, 0, kStoveTop / 2, kStoveHalf, kStoveHalf, kStoveTop / 2, "fixture",
             "0.2 0.2 0.22 1")
      << "<geom name=\"" << e.name << "_burner\" type=\"cylinder\" contype=\"0\" conaffinity=\"0\" pos=\"0 0 "
      << kStoveTop + 0.001 << "\" size=\"" << kBurnerRadius << " 0.001\" rgba=\"0.8 0.25 0.1 1\"/>\n"
      << "<body name=\"" << e.name << "_knob\" pos=\"" << kKnobX << " " << kKnobY << " 0\">\n"
      << "<joint name=\"" << e.name << "_knob\" type=\"hinge\" axis=\"0 0 1\" range=\"0 " << kKnobMax
      << "\" damping=\"0.02\" frictionloss=\"0.01\" armature=\"0.001\"/>\n"
      << "<geom name=\"" << e.name << "_knob_hub\" type=\"cylinder\" class=\"fixture\" pos=\"0 0 0.02\" "
         "size=\"0.012 0.02\" rgba=\"0.1 0.1 0.1 1\" mass=\"0.01\"/>\n"
      << box(e.name + "_knob_lever", 0, -kLeverLength / 2, kLeverZ, 0.005, kLeverLength / 2, 0.01, "fixture",
             "0.9 0.9 0.9 1", "mass=\"0.01\"")
      << "</body>\n</body>\n";
}

void emit_pot(std::ostringstream& out, const Entity& e) {
  using namespace geom;
  const std::string c = "0.5 0.5 0.55 1", m = "mass=\"0.006\"";
  const double wall_h = (kPotRim - 0.008) / 2, wall_z = (kPotRim + 0.008) / 2, o = kPotHalf - 0.004;
  const double post_h = (kPotBarZ - kPotRim) / 2;
  out << "<body name=\"" << e.name << "\" pos=\"0 0 0\">\n<freejoint name=\"" << e.name << "_free\"/>\n"
      << box(e.name + "_bottom", 0, 0, 0.004, kPotHalf, kPotHalf, 0.004, "dyn", c, "mass=\"0.02\"")
      << box(e.name + "_wall_px", o, 0, wall_z, 0.004, kPotHalf, wall_h, "dyn", c, m)
      << box(e.name + "_wall_nx", -o, 0, wall_z, 0.004, kPotHalf, wall_h, "dyn", c, m)
      << box(e.name + "_wall_py", 0, o, wall_z, kPotHalf, 0.004, wall_h, "dyn", c, m)
      << box(e.name + "_wall_ny", 0, -o, wall_z, kPotHalf, 0.004, wall_h, "dyn", c, m)
      << box(e.name + "_post_px", o, 0, kPotRim + post_h, 0.004, 0.006, post_h, "dyn", c, "mass=\"0.002\"")
      << box(e.name + "_post_nx", -o, 0, kPotRim + post_h, 0.004, 0.006, post_h, "dyn", c, "mass=\"0.002\"")
      << box(e.name + "_bar", 0, 0, kPotBarZ, kPotHalf, 0.012, 0.008, "dyn", "0.15 0.15 0.15 1", "mass=\"0.005\"")
      << "</body>\n";
}

}  // namespace

int SceneBuilder::add(EntityKind kind, const std::string& name, Rgba rgba) {
  for (const auto& e : entities_) {
    if (e.name == name) throw Error("scene entity '" + name + "' added twice");
  }
  if (static_cast<int>(entities_.size()) >= kMaxEntities) {
    throw Error("a scene holds at most " + std::to_string(kMaxEntities) + " entities");
  }
  entities_.push_back({kind, name, rgba});
  return static_cast<int>(entities_.size()) - 1;
}

int SceneBuilder::add_block(const std::string& name, Rgba rgba) { return add(EntityKind::kBlock, name, rgba); }
int SceneBuilder::add_basket(const std::string& name) {
  return add(EntityKind::kBasket, name, {0.6f, 0.45f, 0.25f, 1});
}
int SceneBuilder::add_plate(const std::string& name, Rgba rgba) { return add(EntityKind::kPlate, name, rgba); }
int SceneBuilder::add_cabinet(const std::string& name) { return add(EntityKind::kCabinet, name, {1, 1, 1, 1}); }
int SceneBuilder::add_stove(const std::string& name) { return add(EntityKind::kStove, name, {1, 1, 1, 1}); }
int SceneBuilder::add_pot(const std::string& name) { return add(EntityKind::kPot, name, {1, 1, 1, 1}); }

std::string SceneBuilder::xml(int max_image_size) const {
  using namespace geom;
  std::ostringstream out;
  out.precision(6);
  out << "<mujoco model=\"pace_tabletop\">\n"
      << "<compiler angle=\"radian\" autolimits=\"true\"/>\n"
      << "<option timestep=\"" << kTimestep_s << "\" cone=\"elliptic\" impratio=\"3\"/>\n"
      // offsamples 0: no multisampling in the software framebuffer. A 64x64 agent-view render
      // took 0.66 ms with MuJoCo's default 4 samples and 0.22 ms without (bench_sim BM_Render/64,
      // one rasterising thread), and collection renders every frame for the critic's features.
      << "<visual><global offwidth=\"" << max_image_size << "\" offheight=\"" << max_image_size
      << "\"/><quality shadowsize=\"0\" offsamples=\"0\"/><headlight ambient=\"0.35 0.35 0.35\" diffuse=\"0.5 0.5 0.5\"/></visual>\n"
      // Collision classes: table 1, fixtures 2 (never against the table or each other),
      // dynamic bodies 4 (against everything).
      << "<default>\n"
      << "<default class=\"fixture\"><geom contype=\"2\" conaffinity=\"4\" condim=\"4\" friction=\"1 0.02 0.001\"/></default>\n"
      << "<default class=\"dyn\"><geom contype=\"5\" conaffinity=\"7\" condim=\"4\" friction=\"1 0.02 0.001\"/></default>\n"
      << "<default class=\"finger\"><geom contype=\"5\" conaffinity=\"7\" condim=\"4\" friction=\"2 0.05 0.001\" "
         "solref=\"0.005 1\"/></default>\n"
      << "</default>\n"
      << "<worldbody>\n"
      << "<light directional=\"true\" pos=\"0 0 2\" dir=\"0 0 -1\" castshadow=\"false\" diffuse=\"0.6 0.6 0.6\"/>\n"
      << "<geom name=\"table\" type=\"box\" pos=\"0 0 -0.025\" size=\"0.5 0.5 0.025\" rgba=\"0.78 0.72 0.62 1\" "
         "contype=\"1\" conaffinity=\"1\" condim=\"4\" friction=\"1 0.02 0.001\"/>\n"
      << "<camera name=\"agentview\" pos=\"0.75 0 0.62\" xyaxes=\"0 1 0 -0.6 0 0.8\" fovy=\"50\"/>\n";
  // Gripper: the mocap target and the hand it drags through a weld.
  out << "<body name=\"hand_target\" mocap=\"true\" pos=\"" << kHandStart[0] << " " << kHandStart[1] << " "
      << kHandStart[2] << "\"/>\n"
      << "<body name=\"hand\" pos=\"" << kHandStart[0] << " " << kHandStart[1] << " " << kHandStart[2] << "\">\n"
      << "<freejoint name=\"hand_free\"/>\n"
      << box("palm", 0, 0, 0, 0.02, 0.06, 0.01, "dyn", "0.25 0.25 0.28 1", "mass=\"0.3\"")
      << "<camera name=\"eye_in_hand\" pos=\"0 0 -0.012\" xyaxes=\"0 -1 0 1 0 0\" fovy=\"75\"/>\n";
  for (int side = 0; side < 2; ++side) {
    const std::string name = side == 0 ? "finger_left" : "finger_right";
    const double sign = side == 0 ? 1.0 : -1.0;
    out << "<body name=\"" << name << "\">\n"
        << "<joint name=\"" << name << "\" type=\"slide\" axis=\"0 " << sign << " 0\" range=\"0 " << kFingerOpen_m
        << "\" damping=\"8\" armature=\"0.1\" solreflimit=\"0.005 1\"/>\n"
        << box(name + "_pad", 0, sign * kFingerHalfY, kFingerCenterZ, kFingerHalfX, kFingerHalfY, kFingerHalfZ,
               "finger", "0.35 0.35 0.4 1", "mass=\"0.03\"")
        << "</body>\n";
  }
  out << "</body>\n";
  for (const auto& e : entities_) {
    switch (e.kind) {
      case EntityKind::kBlock: emit_block(out, e); break;
      case EntityKind::kBasket: emit_basket(out, e); break;
      case EntityKind::kPlate: emit_plate(out, e); break;
      case EntityKind::kCabinet: emit_cabinet(out, e); break;
      case EntityKind::kStove: emit_stove(out, e); break;
      case EntityKind::kPot: emit_pot(out, e); break;
    }
  }
  out << "</worldbody>\n"
      << "<equality><weld body1=\"hand_target\" body2=\"hand\" solref=\"0.01 1\"/></equality>\n"
      << "<actuator>\n"
      << "<position name=\"finger_left\" joint=\"finger_left\" kp=\"300\" ctrlrange=\"" << kFingerClosedTarget_m << " " << kFingerOpen_m
      << "\" forcerange=\"-5 5\"/>\n"
      << "<position name=\"finger_right\" joint=\"finger_right\" kp=\"300\" ctrlrange=\"" << kFingerClosedTarget_m << " " << kFingerOpen_m
      << "\" forcerange=\"-5 5\"/>\n"
      << "</actuator>\n</mujoco>\n";
  return out.str();
}

}  // namespace pace::sim
