// Offscreen RGB rendering of a MuJoCo model's fixed cameras on the CPU.
#pragma once

#include <mujoco/mujoco.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "eval/env.h"
#include "sim/gl_context.h"

namespace fibertune::sim {

class Renderer {
 public:
  // Creates the GL context and MuJoCo's render context for `model`; images are width x height
  // (at most the model's offwidth x offheight). Throws fibertune::Error naming the backend on
  // a context that cannot be created.
  Renderer(const mjModel* model, GlBackend backend, int width, int height);
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  // Renders fixed camera `camera_id` for the state in `data` into `out` (resized as needed),
  // upright: MuJoCo reads rows bottom-up, so they are flipped here.
  void render(const mjModel* model, mjData* data, int camera_id, eval::Image& out);

  // The geom seen at each pixel of the same view, upright, [height * width] row-major: its id
  // in the model, or -1 where no geom is (the sky). Rendered with MuJoCo's segmentation
  // colours (mjRND_SEGMENT + mjRND_IDCOLOR: unlit, one exact colour per scene geom).
  void segment(const mjModel* model, mjData* data, int camera_id, std::vector<int>& geoms);

  int width() const { return width_; }
  int height() const { return height_; }

 private:
  GlContext gl_;
  int width_, height_;
  mjvScene scene_;
  mjvOption option_;
  mjrContext context_;
  std::vector<uint8_t> rows_;

  void draw(const mjModel* model, mjData* data, int camera_id);
};

}  // namespace fibertune::sim
