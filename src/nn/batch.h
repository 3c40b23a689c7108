// What the loader hands the policy each training step: preprocessed images with camera masks,
// the task text, the normalised and padded state and action chunk, and where it came from.
// Shapes follow pi0.5's preprocessing (ref: lerobot policies/pi05/modeling_pi05.py,
// processor_pi05.py); B = batch size, C = camera slots, S = image size, H = action horizon.
// The data layer fills it (data/loader.h) and the models read it (models/policy.h), so it lives
// in nn/, the layer both build on.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <string>
#include <vector>

namespace fibertune {

struct Batch {
  // [B, C, 3, S, S] float32 in [-1, 1]: each camera resized with padding to S x S, then
  // x * 2 - 1, so the padding is -1. An empty slot (the camera is absent from the dataset or
  // configured as empty) is all -1.
  torch::Tensor images;
  // [B, C] bool: false for an empty slot (pi0.5 excludes it from attention).
  torch::Tensor image_masks;
  // [C] the policy's camera slot names, in slot order.
  std::vector<std::string> camera_names;
  // [B] the task instruction as the dataset stores it (prompt cleaning is the tokenizer's job).
  std::vector<std::string> tasks;
  // [B, Ds_max] float32: the state normalised, then zero-padded from state_dim to Ds_max.
  // pi0.5 discretises only the first state_dim entries into the prompt.
  torch::Tensor state;
  // [B, H, Da_max] float32: actions of frames t .. t+H-1 normalised, then zero-padded from
  // action_dim to Da_max. Offsets past the episode end repeat its last frame (LeRobot's clamp).
  torch::Tensor actions;
  // [B, H] bool: true where the offset ran past the episode end.
  torch::Tensor action_is_pad;
  // [B] int64: the global frame index, the episode index and the frame index in the episode.
  torch::Tensor indices;
  torch::Tensor episode_indices;
  torch::Tensor frame_indices;
  // The unpadded widths (LeRobot's loss truncates to the real action dim).
  int64_t state_dim = 0;
  int64_t action_dim = 0;
  // Where this batch sits in the loader's order.
  int64_t epoch = 0;
  int64_t batch_in_epoch = 0;
  // Where it sits in its global batch (data parallelism, data/loader.h): rows
  // [global_offset, global_offset + size()) of global_size. A policy draws per-sample randomness
  // (pi0.5's flow noise and time) for the whole global batch and keeps these rows, so a sample's
  // draw depends on its place in the global batch, not on how many ranks share it.
  // global_size 0: the batch is the whole global batch (hand-built batches).
  int64_t global_size = 0;
  int64_t global_offset = 0;

  int64_t size() const { return static_cast<int64_t>(tasks.size()); }

  // The tensors moved to `device` (text and counters copied). non_blocking needs pinned
  // host memory to overlap the copy with compute.
  Batch to(const torch::Device& device, bool non_blocking = false) const {
    Batch out = *this;
    for (auto* t : {&out.images, &out.image_masks, &out.state, &out.actions, &out.action_is_pad, &out.indices,
                    &out.episode_indices, &out.frame_indices})
      *t = t->to(device, non_blocking);
    return out;
  }
};

}  // namespace fibertune
