#include "sim/renderer.h"

#include <cstring>

#include "core/error.h"
#include "sim/mujoco_errors.h"

namespace fibertune::sim {

Renderer::Renderer(const mjModel* model, GlBackend backend, int width, int height)
    : gl_(backend, width, height), width_(width), height_(height) {
  check(width <= model->vis.global.offwidth && height <= model->vis.global.offheight,
        "renderer: image ", width, "x", height, " exceeds the model's offscreen buffer ",
        model->vis.global.offwidth, "x", model->vis.global.offheight);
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
    fail("renderer ", gl_backend_name(backend), ": MuJoCo could not create its render context (",
         e.what(), "); pick the other --renderer (osmesa or egl)");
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

void Renderer::render(const mjModel* model, mjData* data, int camera_id, Image& out) {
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
  const size_t row = static_cast<size_t>(width_) * 3;
  rows_.resize(row * height_);
  mjr_readPixels(rows_.data(), nullptr, viewport, &context_);
  out.width = width_;
  out.height = height_;
  out.rgb.resize(rows_.size());
  for (int y = 0; y < height_; ++y)
    std::memcpy(out.rgb.data() + row * y, rows_.data() + row * (height_ - 1 - y), row);
}

}  // namespace fibertune::sim
