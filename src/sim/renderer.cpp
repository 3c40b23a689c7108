#include "sim/renderer.h"

#include <cstring>

#include "core/error.h"
#include "sim/mujoco_errors.h"

namespace fibertune::sim {

Renderer::Renderer(const mjModel* model, GlBackend backend, int width, int height)
    : gl_(backend, width, height), width_(width), height_(height) {
  check(width <= model->vis.global.offwidth && height <= model->vis.global.offheight, "renderer: image ", width, "x",
        height, " exceeds the model's offscreen buffer ", model->vis.global.offwidth, "x", model->vis.global.offheight);
  install_mujoco_error_handler();
  mjv_defaultScene(&scene_);
  mjv_defaultOption(&option_);
  mjr_defaultContext(&context_);
  // Sites (the tool point) are markers for code, not part of what a camera sees.
  for (int i = 0; i < mjNGROUP; ++i) option_.sitegroup[i] = 0;
  mjv_makeScene(model, &scene_, 1000);
  try {
    mjr_makeContext(model, &context_, mjFONTSCALE_50);
  } catch (const Error& e) {
    mjv_freeScene(&scene_);
    fail("renderer ", gl_backend_name(backend), ": MuJoCo could not create its render context (", e.what(),
         "); pick the other --renderer (osmesa or egl)");
  }
  mjr_setBuffer(mjFB_OFFSCREEN, &context_);
  check(context_.currentBuffer == mjFB_OFFSCREEN, "renderer ", gl_backend_name(backend),
        ": no offscreen framebuffer (ARB_framebuffer_object); pick the other --renderer");
}

Renderer::~Renderer() {
  gl_.make_current();
  mjr_freeContext(&context_);
  mjv_freeScene(&scene_);
}

void Renderer::draw(const mjModel* model, mjData* data, int camera_id) {
  check(camera_id >= 0 && camera_id < model->ncam, "renderer: no camera with id ", camera_id);
  gl_.make_current();
  mjr_setBuffer(mjFB_OFFSCREEN, &context_);
  mjvCamera camera;
  mjv_defaultCamera(&camera);
  camera.type = mjCAMERA_FIXED;
  camera.fixedcamid = camera_id;
  mjv_updateScene(model, data, &option_, nullptr, &camera, mjCAT_ALL, &scene_);
  const mjrRect viewport = {0, 0, width_, height_};
  mjr_render(viewport, &scene_, &context_);
  rows_.resize(static_cast<size_t>(width_) * 3 * height_);
  mjr_readPixels(rows_.data(), nullptr, viewport, &context_);
}

void Renderer::render(const mjModel* model, mjData* data, int camera_id, eval::Image& out) {
  draw(model, data, camera_id);
  const size_t row = static_cast<size_t>(width_) * 3;
  out.width = width_;
  out.height = height_;
  out.rgb.resize(rows_.size());
  for (int y = 0; y < height_; ++y) std::memcpy(out.rgb.data() + row * y, rows_.data() + row * (height_ - 1 - y), row);
}

void Renderer::segment(const mjModel* model, mjData* data, int camera_id, std::vector<int>& geoms) {
  scene_.flags[mjRND_SEGMENT] = scene_.flags[mjRND_IDCOLOR] = 1;
  try {
    draw(model, data, camera_id);
  } catch (...) {
    scene_.flags[mjRND_SEGMENT] = scene_.flags[mjRND_IDCOLOR] = 0;
    throw;
  }
  scene_.flags[mjRND_SEGMENT] = scene_.flags[mjRND_IDCOLOR] = 0;
  geoms.assign(static_cast<size_t>(width_) * height_, -1);
  for (int y = 0; y < height_; ++y) {
    const uint8_t* src = rows_.data() + static_cast<size_t>(width_) * 3 * (height_ - 1 - y);
    for (int x = 0; x < width_; ++x, src += 3) {
      // The colour encodes the scene geom's index + 1 (0: nothing drawn).
      const int segid = (src[0] | src[1] << 8 | src[2] << 16) - 1;
      if (segid < 0 || segid >= scene_.ngeom) continue;
      const mjvGeom& g = scene_.geoms[segid];
      if (g.objtype == mjOBJ_GEOM) geoms[static_cast<size_t>(y) * width_ + x] = g.objid;
    }
  }
}

}  // namespace fibertune::sim
