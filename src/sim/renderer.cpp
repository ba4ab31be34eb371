#include "sim/renderer.h"

#include <GL/osmesa.h>

#include <cstdlib>
#include <cstring>
#include <mutex>

#include "core/error.h"

namespace pace::sim {

namespace {
// MuJoCo's OpenGL layer keeps process-wide state (loaded GL entry points) and Mesa's
// software contexts crash when driven from two threads at once, so renders take turns.
std::mutex& render_mutex() {
  static std::mutex mutex;
  return mutex;
}
void release_current() { OSMesaMakeCurrent(nullptr, nullptr, GL_UNSIGNED_BYTE, 0, 0); }

// Mesa's llvmpipe rasterises on a pool of its own threads (one per core) by default. Our
// pictures are 64-128 pixels square and renders already take turns, so waking that pool costs
// more than it saves: measured with bench_sim's BM_Render/64, 1.10 ms wall per render with the
// pool against 0.66 ms in the calling thread (docs/experiments.md, 2026-12-14 session 7). Set
// once, before the first context, and only when the user has not chosen a value.
void rasterise_in_calling_thread() {
  static std::once_flag once;
  std::call_once(once, [] { setenv("LP_NUM_THREADS", "0", /*overwrite=*/0); });
}
}  // namespace

Renderer::Renderer(const mjModel* model, int max_size) : max_size_(max_size) {
  std::lock_guard<std::mutex> lock(render_mutex());
  rasterise_in_calling_thread();
  if (model->vis.global.offwidth < max_size || model->vis.global.offheight < max_size) {
    throw Error("the model's offscreen buffer is smaller than " + std::to_string(max_size) + " pixels");
  }
  OSMesaContext ctx = OSMesaCreateContextExt(OSMESA_RGBA, 24, 0, 0, nullptr);
  if (!ctx) throw Error("rendering needs an OpenGL context, and OSMesa could not create one");
  context_ = ctx;
  buffer_.assign(static_cast<size_t>(max_size) * max_size * 4, 0);
  if (!OSMesaMakeCurrent(ctx, buffer_.data(), GL_UNSIGNED_BYTE, max_size, max_size)) {
    OSMesaDestroyContext(ctx);
    context_ = nullptr;
    throw Error("rendering needs an OpenGL context, and OSMesa could not make one current");
  }
  mjv_defaultScene(&scene_);
  mjr_defaultContext(&gl_);
  mjv_defaultOption(&option_);
  mjv_defaultCamera(&camera_);
  mjv_makeScene(model, &scene_, 1000);
  mjr_makeContext(model, &gl_, mjFONTSCALE_100);
  mjr_setBuffer(mjFB_OFFSCREEN, &gl_);
  if (gl_.currentBuffer != mjFB_OFFSCREEN) {
    mjr_freeContext(&gl_);
    mjv_freeScene(&scene_);
    OSMesaDestroyContext(ctx);
    context_ = nullptr;
    throw Error("the OpenGL context has no offscreen framebuffer");
  }
  release_current();
}

Renderer::~Renderer() {
  if (!context_) return;
  std::lock_guard<std::mutex> lock(render_mutex());
  OSMesaMakeCurrent(static_cast<OSMesaContext>(context_), buffer_.data(), GL_UNSIGNED_BYTE, max_size_, max_size_);
  mjr_freeContext(&gl_);
  mjv_freeScene(&scene_);
  release_current();
  OSMesaDestroyContext(static_cast<OSMesaContext>(context_));
}

void Renderer::render(const mjModel* model, mjData* data, const std::string& camera, int size,
                      std::vector<uint8_t>& rgb) {
  if (size < 1 || size > max_size_) throw Error("image size " + std::to_string(size) + " is outside 1.." + std::to_string(max_size_));
  const int cam = mj_name2id(model, mjOBJ_CAMERA, camera.c_str());
  if (cam < 0) throw Error("scene has no camera '" + camera + "'");
  std::lock_guard<std::mutex> lock(render_mutex());
  if (!OSMesaMakeCurrent(static_cast<OSMesaContext>(context_), buffer_.data(), GL_UNSIGNED_BYTE, max_size_,
                         max_size_)) {
    throw Error("could not make the OSMesa context current");
  }
  mjr_setBuffer(mjFB_OFFSCREEN, &gl_);
  camera_.type = mjCAMERA_FIXED;
  camera_.fixedcamid = cam;
  mjv_updateScene(model, data, &option_, nullptr, &camera_, mjCAT_ALL, &scene_);
  mjrRect viewport = {0, 0, size, size};
  mjr_render(viewport, &scene_, &gl_);
  const size_t row = static_cast<size_t>(size) * 3;
  flipped_.resize(row * static_cast<size_t>(size));
  mjr_readPixels(flipped_.data(), nullptr, viewport, &gl_);
  release_current();
  rgb.resize(flipped_.size());
  // OpenGL's rows run bottom-up.
  for (int y = 0; y < size; ++y) {
    std::memcpy(rgb.data() + static_cast<size_t>(y) * row, flipped_.data() + static_cast<size_t>(size - 1 - y) * row, row);
  }
}

}  // namespace pace::sim
