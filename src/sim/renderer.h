#pragma once
// MuJoCo's own renderer, offscreen on an OSMesa (software) OpenGL context, so that images
// need no display. One renderer per Env; its context is made current before every render,
// so an Env may render from whichever pool thread steps it (never from two at once).
#include <mujoco/mujoco.h>

#include <cstdint>
#include <string>
#include <vector>

namespace pace::sim {

class Renderer {
 public:
  // max_size: largest square image (the model's offscreen buffer must be at least as big).
  // No OpenGL context: a pace::Error.
  Renderer(const mjModel* model, int max_size);
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  // rgb: size*size*3 bytes, row 0 at the top of the picture.
  void render(const mjModel* model, mjData* data, const std::string& camera, int size, std::vector<uint8_t>& rgb);

 private:
  void* context_ = nullptr;          // OSMesaContext
  std::vector<unsigned char> buffer_;  // OSMesa's colour buffer
  int max_size_;
  mjvScene scene_;
  mjrContext gl_;
  mjvOption option_;
  mjvCamera camera_;
  std::vector<uint8_t> flipped_;
};

}  // namespace pace::sim
