#include "pretrain/scene_set.h"

#include <algorithm>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "core/error.h"
#include "core/temp_dir.h"
#include "data/image_transforms.h"
#include "io/video/decoder.h"
#include "sim/expert.h"
#include "sim/pickplace_env.h"
#include "sim/rng.h"

namespace fibertune::pretrain {
namespace {

constexpr uint64_t kFrameStream = 0x7363656e65ull;  // "scene"

// Class fractions per patch of a render_size^2 class map, [G * G, C].
torch::Tensor patch_fractions(const std::vector<uint8_t>& classes, int size, int64_t grid, int64_t num_classes) {
  auto out = torch::zeros({grid * grid, num_classes}, torch::kFloat32);
  auto acc = out.accessor<float, 2>();
  const int64_t cell = size / grid;
  for (int64_t y = 0; y < size; ++y)
    for (int64_t x = 0; x < size; ++x)
      acc[(y / cell) * grid + x / cell][classes[static_cast<size_t>(y * size + x)]] += 1.0f;
  return out / static_cast<float>(cell * cell);
}

// Encodes the frames [N, H, W, 3] uint8 as one video and decodes them back in place, through a
// file in a scratch folder.
void through_codec(torch::Tensor& rgb, const video::WriterOptions& codec) {
  const int64_t n = rgb.size(0);
  const int h = static_cast<int>(rgb.size(1)), w = static_cast<int>(rgb.size(2));
  const TempDir dir("fibertune-scenes");
  const auto file = dir.path() / "scenes.mp4";
  const auto bytes = static_cast<size_t>(h) * static_cast<size_t>(w) * 3;
  video::Writer writer(file, w, h, codec);
  for (int64_t i = 0; i < n; ++i) writer.write({rgb[i].data_ptr<uint8_t>(), bytes});
  writer.close();
  std::vector<double> times(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) times[static_cast<size_t>(i)] = static_cast<double>(i) / codec.fps;
  video::Decoder decoder(file, {.threads = 1});
  decoder.frames_at(times, {rgb.data_ptr<uint8_t>(), bytes * static_cast<size_t>(n)});
}

}  // namespace

SceneSet SceneSet::slice(int64_t begin, int64_t end) const {
  SceneSet s = *this;
  s.images = images.slice(0, begin, end);
  s.labels = labels.slice(0, begin, end);
  s.color = color.slice(0, begin, end);
  s.block_xy = block_xy.slice(0, begin, end);
  s.distractors = distractors.slice(0, begin, end);
  return s;
}

SceneSet render_scene_set(const SceneSetOptions& o) {
  check(o.scenes >= 1, "scene set: scenes must be >= 1, got ", o.scenes);
  check(o.grid >= 1 && o.render_size % o.grid == 0, "scene set: render size ", o.render_size,
        " is not a multiple of the patch grid ", o.grid);
  check(!o.distractor_counts.empty(), "scene set: no distractor counts given");
  // One scene per (layout, distractor count): both are construction options.
  std::vector<std::unique_ptr<sim::PickPlaceEnv>> envs;
  for (const auto layout : sim::kAllLayouts) {
    for (int n : o.distractor_counts) {
      sim::PickPlaceOptions eo;
      eo.scene.image_width = eo.scene.image_height = o.render_size;
      eo.scene.num_distractors = n;
      eo.layout = layout;
      eo.renderer = o.renderer;
      eo.render = false;  // frames are rendered explicitly, only the chosen ones
      envs.push_back(std::make_unique<sim::PickPlaceEnv>(eo));
    }
  }
  const size_t counts = o.distractor_counts.size();
  const auto& palette = envs.front()->palette();
  const int64_t colors = static_cast<int64_t>(palette.size());
  SceneSet set;
  set.num_classes = envs.front()->num_scene_classes();
  for (const auto& c : palette) set.colors.push_back(c.name);
  auto rgb = torch::empty({o.scenes, o.render_size, o.render_size, 3}, torch::kUInt8);
  set.labels = torch::empty({o.scenes, o.grid * o.grid, set.num_classes}, torch::kFloat32);
  set.color = torch::empty({o.scenes}, torch::kInt64);
  set.block_xy = torch::empty({o.scenes, 2}, torch::kFloat32);
  set.distractors = torch::empty({o.scenes}, torch::kInt64);

  sim::ScriptedExpert expert;
  for (int64_t i = 0; i < o.scenes; ++i) {
    const int64_t c = i % colors;
    const size_t layouts = std::size(sim::kAllLayouts);
    const size_t layout = static_cast<size_t>(i / colors) % layouts;
    const size_t count = static_cast<size_t>(i / (static_cast<int64_t>(layouts) * colors)) % counts;
    auto& env = *envs[layout * counts + count];
    env.set_condition(palette[static_cast<size_t>(c)].name);
    const uint64_t seed = sim::derive_seed(o.seed, kFrameStream, static_cast<uint64_t>(i));
    expert.reset(seed);
    eval::Observation obs = env.reset(seed);
    sim::Rng pick(sim::derive_seed(seed, 1, 0));
    const int64_t last = std::max<int64_t>(1, expert.planned_steps());
    const int64_t frame = static_cast<int64_t>(pick.uniform() * static_cast<double>(last));
    for (int64_t t = 0; t < frame; ++t) {
      const auto step = env.step(expert.plan(obs, 1)[0]);
      obs = step.observation;
      if (step.done) break;
    }
    const eval::Image image = env.render("front");
    std::memcpy(rgb[i].data_ptr<uint8_t>(), image.rgb.data(), image.rgb.size());
    set.labels[i] = patch_fractions(env.scene_classes("front"), o.render_size, o.grid, set.num_classes);
    set.color[i] = c;
    set.distractors[i] = o.distractor_counts[count];
    set.block_xy[i][0] = static_cast<float>(obs.privileged.cube_pos[0]);
    set.block_xy[i][1] = static_cast<float>(obs.privileged.cube_pos[1]);
    if (o.progress) o.progress(i + 1, o.scenes);
  }
  if (o.codec) through_codec(rgb, *o.codec);
  set.images = pi05_image_preprocess(rgb, o.image_size);
  return set;
}

}  // namespace fibertune::pretrain
