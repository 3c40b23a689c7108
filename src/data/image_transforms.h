// Image preprocessing for the policies' vision towers.
//
// pi0.5 (ref: lerobot policies/pi05 + common/vla_utils.py resize_with_pad_torch): a float image
// in [0, 1] that is not already size x size is resized preserving aspect, with
// ratio = max(W / size, H / size) and new size (int(H / ratio), int(W / ratio)), by bilinear
// interpolation with align_corners = false and no antialiasing, clamped to [0, 1], then
// zero-padded to size x size with the padding centred (top / left get floor(pad / 2)).
// to_signed_unit then maps [0, 1] to [-1, 1], so the padding becomes -1.
//
// The three LibTorch functions below are the reference. pi05_image_preprocess does the same
// three steps in one pass over uint8 pixels (a separable resize from precomputed tap tables,
// SIMD where the CPU has AVX2, written straight into the CHW output) and matches the
// reference to float rounding (~1e-6 in [-1, 1] units).
#pragma once

#include <cstdint>

#include <torch/torch.h>

namespace fibertune {

// uint8 HWC [H, W, C] or [B, H, W, C] -> float32 CHW [C, H, W] / [B, C, H, W] in [0, 1].
torch::Tensor uint8_hwc_to_unit_chw(const torch::Tensor& image);

// images [B, C, H, W] or [C, H, W], float in [0, 1] -> [..., C, size, size].
torch::Tensor resize_with_pad(const torch::Tensor& images, int64_t size);

// x * 2 - 1.
torch::Tensor to_signed_unit(const torch::Tensor& images);

// to_signed_unit(resize_with_pad(uint8_hwc_to_unit_chw(images), size)) in one pass:
// uint8 [H, W, C] or [B, H, W, C] (any strides) -> float32 [C, size, size] / [B, C, size, size]
// in [-1, 1], the images of a batch in parallel. Throws fibertune::Error for another dtype or
// rank, an empty image, size <= 0, or a shape that collapses to nothing at `size`.
torch::Tensor pi05_image_preprocess(const torch::Tensor& images, int64_t size);

// The same into `out`, a contiguous float32 CPU tensor of the result's shape, so a loader can
// reuse its batch buffers (first-touch page faults of a fresh 19 MB batch cost more than the
// transform itself). Throws fibertune::Error, in addition, when `out` is not such a tensor.
void pi05_image_preprocess(const torch::Tensor& images, int64_t size, torch::Tensor& out);

// The same for one image in memory: `image` is height x width x channels uint8, rows packed
// (row stride width * channels); writes channels x size x size floats to `out`. Same errors.
void preprocess_uint8_hwc(const uint8_t* image, int64_t height, int64_t width, int64_t channels, int64_t size,
                          float* out);

// Which implementation the two functions above use: the fastest this CPU has (AVX2 on x86-64
// that has it), or the portable C++ one everywhere. Process-wide; for tests and benchmarks.
enum class ImageKernel { kBest, kPortable };
void set_image_kernel(ImageKernel kernel);
ImageKernel image_kernel();
// Whether kBest is more than the portable code on this CPU.
bool image_kernel_has_simd();

}  // namespace fibertune
