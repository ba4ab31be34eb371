#pragma once
// Dimensions of the generated scene, shared by the MJCF builder, the predicates and the
// expert so that all three agree. Metres and radians; the table top is z = 0 and the
// agent-view camera looks from +x.
#include <array>
#include <cmath>

namespace pace::sim {

using Vec3 = std::array<double, 3>;

inline Vec3 add(const Vec3& a, const Vec3& b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
inline Vec3 sub(const Vec3& a, const Vec3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
inline double norm(const Vec3& a) { return std::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]); }
inline double norm_xy(const Vec3& a) { return std::sqrt(a[0] * a[0] + a[1] * a[1]); }

namespace geom {
// Control: 20 Hz over 25 substeps of 2 ms.
inline constexpr double kTimestep_s = 0.002;
inline constexpr int kSubsteps = 25;
inline constexpr double kMaxDeltaPos_m = 0.02;     // per control step, per axis
inline constexpr double kMaxDeltaRot_rad = 0.1;    // per control step, axis-angle norm
inline constexpr double kMaxMocapLead_m = 0.06;    // mocap target never runs further ahead of the hand
inline constexpr Vec3 kWorkspaceLo = {-0.4, -0.4, 0.05};
inline constexpr Vec3 kWorkspaceHi = {0.4, 0.4, 0.4};
inline constexpr Vec3 kHandStart = {0.2, 0.0, 0.22};

// Gripper: the hand origin is the palm centre; fingers hang below it and slide along the
// hand's y axis. A grasp puts the hand kGraspHeight above the grasp point.
inline constexpr double kFingerOpen_m = 0.045;     // per finger, so 9 cm maximum width
// The closed command aims past the joint limit so that a thin handle is squeezed as firmly
// as a block (position gain times the remaining error).
inline constexpr double kFingerClosedTarget_m = -0.02;
inline constexpr double kFingerHalfX = 0.01, kFingerHalfY = 0.006, kFingerHalfZ = 0.025;
inline constexpr double kFingerCenterZ = -0.035;   // tips at -0.06
inline constexpr double kGraspHeight = 0.045;
inline constexpr double kTravelHeight = 0.2;       // hand z for carrying over obstacles

inline constexpr double kBlockHalf = 0.02;

inline constexpr double kBasketInnerHalf = 0.07, kBasketWall = 0.006, kBasketHeight = 0.065;
inline constexpr double kBasketFloorTop = 0.006;

inline constexpr double kPlateRadius = 0.06, kPlateTop = 0.008;

// Cabinet: a fixed housing with a tray sliding out along +x.
inline constexpr double kTrayInnerHalf = 0.086;
inline constexpr double kTrayFloorTop = 0.02;      // world z
inline constexpr double kTrayWallTop = 0.06;       // world z
inline constexpr double kTrayOpenMax = 0.16;
inline constexpr double kDrawerOpenAbove = 0.12;   // "open" predicate
inline constexpr double kDrawerClosedBelow = 0.015;
inline constexpr double kHandleGapX = 0.114;       // tray-frame x of the gap between front and bar
inline constexpr double kHandleBarX = 0.139;
inline constexpr double kHandleZ = 0.042;
inline constexpr double kHousingFrontX = 0.09;     // tray-frame x where the housing top ends

// Stove: base with a burner zone, and a knob with a lever on a vertical hinge, in front (+x).
inline constexpr double kStoveHalf = 0.08, kStoveTop = 0.02, kBurnerRadius = 0.05;
inline constexpr double kKnobX = 0.13, kKnobY = 0.06;  // in the stove frame
inline constexpr double kLeverLength = 0.06, kLeverZ = 0.02;
inline constexpr double kKnobMax = 1.57;
inline constexpr double kKnobOnAbove = 1.0;

// Pot: open box with a bail handle (a bar along x above the rim).
inline constexpr double kPotHalf = 0.045, kPotRim = 0.054, kPotBarZ = 0.083, kPotBarHalfY = 0.012;
}  // namespace geom

}  // namespace pace::sim
