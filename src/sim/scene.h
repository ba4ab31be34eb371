#pragma once
// Builds the MJCF of a task's scene: table, floating parallel-jaw gripper driven by a mocap
// body, cameras, and the entities a task adds. Nothing is loaded from disk.
#include <array>
#include <string>
#include <vector>

namespace pace::sim {

enum class EntityKind { kBlock, kBasket, kPlate, kCabinet, kStove, kPot };

using Rgba = std::array<float, 4>;
inline constexpr Rgba kColorRed{0.85f, 0.15f, 0.12f, 1}, kColorBlue{0.15f, 0.3f, 0.85f, 1},
    kColorGreen{0.15f, 0.7f, 0.25f, 1}, kColorYellow{0.95f, 0.8f, 0.1f, 1}, kColorWhite{0.92f, 0.92f, 0.9f, 1};

struct Entity {
  EntityKind kind;
  std::string name;  // MJCF body name
  Rgba rgba;
  // Blocks and the pot have a free joint; fixtures (basket, plate, cabinet, stove) are mocap
  // bodies so that an initial state can move them without recompiling the model.
  bool movable() const { return kind == EntityKind::kBlock || kind == EntityKind::kPot; }
};

// Body slots of the `state` observation: every task's state has the same width.
inline constexpr int kMaxEntities = 6;

class SceneBuilder {
 public:
  // Each returns the entity index used by predicates, layouts and the state observation.
  int add_block(const std::string& name, Rgba rgba);
  int add_basket(const std::string& name);
  int add_plate(const std::string& name, Rgba rgba = kColorWhite);
  int add_cabinet(const std::string& name);
  int add_stove(const std::string& name);
  int add_pot(const std::string& name);

  const std::vector<Entity>& entities() const { return entities_; }
  // The whole MJCF document; offscreen buffer sized for images up to max_image_size.
  std::string xml(int max_image_size = 128) const;

 private:
  int add(EntityKind kind, const std::string& name, Rgba rgba);
  std::vector<Entity> entities_;
};

}  // namespace pace::sim
