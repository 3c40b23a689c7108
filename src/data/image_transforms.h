// Image preprocessing for the policies' vision towers.
//
// pi0.5 (ref: lerobot policies/pi05 + common/vla_utils.py resize_with_pad_torch): a float image
// in [0, 1] that is not already size x size is resized preserving aspect, with
// ratio = max(W / size, H / size) and new size (int(H / ratio), int(W / ratio)), by bilinear
// interpolation with align_corners = false and no antialiasing, clamped to [0, 1], then
// zero-padded to size x size with the padding centred (top / left get floor(pad / 2)).
// to_signed_unit then maps [0, 1] to [-1, 1], so the padding becomes -1.
#pragma once

#include <torch/torch.h>

namespace fibertune {

// uint8 HWC [H, W, C] or [B, H, W, C] -> float32 CHW [C, H, W] / [B, C, H, W] in [0, 1].
torch::Tensor uint8_hwc_to_unit_chw(const torch::Tensor& image);

// images [B, C, H, W] or [C, H, W], float in [0, 1] -> [..., C, size, size].
torch::Tensor resize_with_pad(const torch::Tensor& images, int64_t size);

// x * 2 - 1.
torch::Tensor to_signed_unit(const torch::Tensor& images);

}  // namespace fibertune
