#include "data/image_transforms.h"

#include "core/error.h"

namespace fibertune {

torch::Tensor uint8_hwc_to_unit_chw(const torch::Tensor& image) {
  check(image.scalar_type() == torch::kByte && (image.dim() == 3 || image.dim() == 4),
        "image: expected uint8 [H, W, C] or [B, H, W, C], got ", image.scalar_type(), " ",
        image.sizes());
  const auto chw = image.dim() == 3 ? image.permute({2, 0, 1}) : image.permute({0, 3, 1, 2});
  return chw.to(torch::kFloat).div_(255.0).contiguous();
}

torch::Tensor resize_with_pad(const torch::Tensor& images, int64_t size) {
  check(images.dim() == 3 || images.dim() == 4, "resize_with_pad: expected [C, H, W] or [B, C, H, W], got ",
        images.sizes());
  check(images.is_floating_point(), "resize_with_pad: expected a float image in [0, 1], got ",
        images.scalar_type());
  check(size > 0, "resize_with_pad: target size must be positive, got ", size);
  const bool batched = images.dim() == 4;
  const auto x = batched ? images : images.unsqueeze(0);
  const int64_t h = x.size(2), w = x.size(3);
  if (h == size && w == size) return images;
  const double ratio = std::max(static_cast<double>(w) / size, static_cast<double>(h) / size);
  const auto new_h = static_cast<int64_t>(h / ratio), new_w = static_cast<int64_t>(w / ratio);
  check(new_h > 0 && new_w > 0, "resize_with_pad: ", h, " x ", w, " collapses to an empty image at ", size);
  auto resized = torch::nn::functional::interpolate(
                     x, torch::nn::functional::InterpolateFuncOptions()
                            .size(std::vector<int64_t>{new_h, new_w})
                            .mode(torch::kBilinear)
                            .align_corners(false))
                     .clamp_(0.0, 1.0);
  const int64_t pad_h = size - new_h, pad_w = size - new_w;
  if (pad_h == 0 && pad_w == 0) return batched ? resized : resized.squeeze(0);
  // constant_pad_nd takes (left, right, top, bottom) for the last two dimensions.
  resized = torch::constant_pad_nd(resized, {pad_w / 2, pad_w - pad_w / 2, pad_h / 2, pad_h - pad_h / 2}, 0);
  return batched ? resized : resized.squeeze(0);
}

torch::Tensor to_signed_unit(const torch::Tensor& images) { return images.mul(2.0).sub_(1.0); }

}  // namespace fibertune
