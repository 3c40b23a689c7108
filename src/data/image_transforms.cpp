#include "data/image_transforms.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <atomic>
#include <cstring>
#include <memory>
#include <vector>

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
// The AVX2 kernels are compiled for that target only, and chosen at run time (have_avx2), so
// the build needs no -march flag and runs on any x86-64.
#define FIBERTUNE_IMAGE_AVX2 1
#define FIBERTUNE_TARGET_AVX2 __attribute__((target("avx2,fma")))
#endif

#include "core/error.h"

namespace fibertune {

torch::Tensor uint8_hwc_to_unit_chw(const torch::Tensor& image) {
  check(image.scalar_type() == torch::kByte && (image.dim() == 3 || image.dim() == 4),
        "image: expected uint8 [H, W, C] or [B, H, W, C], got ", image.scalar_type(), " ", image.sizes());
  const auto chw = image.dim() == 3 ? image.permute({2, 0, 1}) : image.permute({0, 3, 1, 2});
  return chw.to(torch::kFloat).div_(255.0).contiguous();
}

torch::Tensor resize_with_pad(const torch::Tensor& images, int64_t size) {
  check(images.dim() == 3 || images.dim() == 4, "resize_with_pad: expected [C, H, W] or [B, C, H, W], got ",
        images.sizes());
  check(images.is_floating_point(), "resize_with_pad: expected a float image in [0, 1], got ", images.scalar_type());
  check(size > 0, "resize_with_pad: target size must be positive, got ", size);
  const bool batched = images.dim() == 4;
  const auto x = batched ? images : images.unsqueeze(0);
  const int64_t h = x.size(2), w = x.size(3);
  if (h == size && w == size) return images;
  const double ratio = std::max(static_cast<double>(w) / size, static_cast<double>(h) / size);
  const auto new_h = static_cast<int64_t>(h / ratio), new_w = static_cast<int64_t>(w / ratio);
  check(new_h > 0 && new_w > 0, "resize_with_pad: ", h, " x ", w, " collapses to an empty image at ", size);
  auto resized = torch::nn::functional::interpolate(x, torch::nn::functional::InterpolateFuncOptions()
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

// ---- The fused uint8 path ---------------------------------------------------------------
//
// Separable bilinear resize, horizontal pass first: each source row that an output row needs
// is resampled once into a float row buffer per channel (two buffers, as consecutive output
// rows share source rows), and each output row blends two such rows, scales to [-1, 1] and
// clamps in one contiguous loop written straight into the CHW output. The horizontal pass
// needs a gather; on AVX2 it is a byte shuffle: four outputs of a channel read a 16-byte
// window of its deinterleaved plane, so one vpshufb per 8 outputs picks their source bytes
// (zero-extended to 32 bits) and the multiply-adds run 8 wide. Strong downscales whose four
// outputs span more than 16 source pixels (640 -> 224) take the portable horizontal pass.
//
// Where the time goes (256 x 256 -> 224, one thread, a 2-core AMD EPYC virtual machine): ~48 us
// per image, about 21 us horizontal and 18 us vertical; the vertical pass is bound by writing
// 588 KB of floats per image, hence the streaming stores. An AVX2 vgatherdps horizontal pass
// measured 2.3x slower than the shuffle, and an auto-vectorised one as slow as scalar code.

namespace {

constexpr const char* kWho = "pi05_image_preprocess";

// Where the resized image lands in the size x size output (ref: lerobot
// resize_with_pad_torch; the same arithmetic as resize_with_pad above).
struct Geometry {
  int64_t new_h = 0, new_w = 0, top = 0, left = 0;
};

Geometry geometry(int64_t h, int64_t w, int64_t size) {
  check(size > 0, kWho, ": target size must be positive, got ", size);
  check(h > 0 && w > 0, kWho, ": empty image ", h, " x ", w);
  if (h == size && w == size) return {h, w, 0, 0};
  const double ratio = std::max(static_cast<double>(w) / size, static_cast<double>(h) / size);
  Geometry g;
  g.new_h = static_cast<int64_t>(h / ratio);
  g.new_w = static_cast<int64_t>(w / ratio);
  check(g.new_h > 0 && g.new_w > 0, kWho, ": ", h, " x ", w, " collapses to an empty image at ", size);
  g.top = (size - g.new_h) / 2;
  g.left = (size - g.new_w) / 2;
  return g;
}

// One axis of the resize: for each output index the two source indices and their weights.
struct Axis {
  std::vector<int32_t> i0, i1;
  std::vector<float> l0, l1;
};

// ref: ATen/native/UpSample.h area_pixel_compute_scale, area_pixel_compute_source_index and
// compute_source_index_and_lambda with align_corners = false: the scale in float, the source
// coordinate in double (the CPU accumulate type of float), clamped at 0; an axis whose size
// does not change is copied.
Axis linear_axis(int64_t in, int64_t out) {
  Axis a;
  a.i0.resize(static_cast<size_t>(out));
  a.i1.resize(a.i0.size());
  a.l0.resize(a.i0.size());
  a.l1.resize(a.i0.size());
  const float scale = static_cast<float>(in) / static_cast<float>(out);
  for (int64_t o = 0; o < out; ++o) {
    const auto k = static_cast<size_t>(o);
    if (in == out) {
      a.i0[k] = a.i1[k] = static_cast<int32_t>(o);
      a.l0[k] = 1.0f;
      a.l1[k] = 0.0f;
      continue;
    }
    double real = static_cast<double>(scale) * (static_cast<double>(o) + 0.5) - 0.5;
    if (real < 0) real = 0;
    const auto i = static_cast<int64_t>(real);
    a.i0[k] = static_cast<int32_t>(i);
    a.i1[k] = static_cast<int32_t>(i + (i < in - 1 ? 1 : 0));
    a.l1[k] = static_cast<float>(real - static_cast<double>(i));
    a.l0[k] = 1.0f - a.l1[k];
  }
  return a;
}

bool have_avx2() {
#ifdef FIBERTUNE_IMAGE_AVX2
  static const bool yes = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return yes;
#else
  return false;
#endif
}

std::atomic<ImageKernel> g_kernel{ImageKernel::kBest};

// Everything that depends only on the shapes, shared by the images of a batch.
struct Plan {
  int64_t h = 0, w = 0, c = 0, size = 0;
  Geometry g;
  Axis rows, cols;
  // AVX2 horizontal pass: output columns in groups of 4 (padded to whole pairs of groups),
  // each reading 16 bytes of a channel plane from base[group]; mask0 / mask1 (16 bytes per
  // group) move the bytes of the first / second source pixel of each output into the low byte
  // of its 32-bit lane (0x80 zeroes the rest); w0 / w1 are the weights.
  bool avx2 = false;         // the AVX2 vertical pass
  bool simd = false;         // the AVX2 horizontal pass (avx2, and every group fits its window)
  int64_t pairs = 0;         // pairs of groups: 8 outputs each
  int64_t plane_stride = 0;  // bytes per deinterleaved channel plane, with room to over-read
  std::vector<int32_t> base;
  std::vector<uint8_t> mask0, mask1;
  std::vector<float> w0, w1;
  int64_t hstride = 0;  // floats per channel in a horizontal row buffer

  Plan(int64_t height, int64_t width, int64_t channels, int64_t target)
      : h(height), w(width), c(channels), size(target), g(geometry(height, width, target)) {
    check(channels > 0, kWho, ": expected at least one channel, got ", channels);
    check(height < (int64_t{1} << 30) && width < (int64_t{1} << 30), kWho, ": image ", height, " x ", width,
          " is too large");
    rows = linear_axis(h, g.new_h);
    cols = linear_axis(w, g.new_w);
    avx2 = have_avx2() && g_kernel.load(std::memory_order_relaxed) == ImageKernel::kBest;
    simd = avx2;
    pairs = (g.new_w + 7) / 8;
    const int64_t groups = 2 * pairs;
    base.assign(static_cast<size_t>(groups), 0);
    mask0.assign(static_cast<size_t>(groups * 16), 0x80);
    mask1.assign(mask0.size(), 0x80);
    w0.assign(static_cast<size_t>(groups * 4), 0.0f);
    w1.assign(w0.size(), 0.0f);
    for (int64_t group = 0; group < groups && simd; ++group) {
      // Columns past the end repeat the last one with zero weight: in bounds, never stored.
      const auto column = [&](int64_t x) { return static_cast<size_t>(std::min(x, g.new_w - 1)); };
      const int32_t first = cols.i0[column(4 * group)];
      base[static_cast<size_t>(group)] = first;
      for (int64_t lane = 0; lane < 4; ++lane) {
        const int64_t x = 4 * group + lane;
        const size_t k = column(x);
        const int32_t d0 = cols.i0[k] - first, d1 = cols.i1[k] - first;
        if (d1 > 15) {  // a strong downscale: four outputs span more than 16 source pixels
          simd = false;
          break;
        }
        mask0[static_cast<size_t>(group * 16 + lane * 4)] = static_cast<uint8_t>(d0);
        mask1[static_cast<size_t>(group * 16 + lane * 4)] = static_cast<uint8_t>(d1);
        w0[static_cast<size_t>(x)] = x < g.new_w ? cols.l0[k] : 0.0f;
        w1[static_cast<size_t>(x)] = x < g.new_w ? cols.l1[k] : 0.0f;
      }
    }
    plane_stride = (w + 16 + 31) / 32 * 32;
    hstride = simd ? pairs * 8 : g.new_w;
  }
};

// Per-thread buffers.
struct Scratch {
  std::vector<uint8_t> planes;  // c deinterleaved planes (AVX2 path)
  std::vector<float> rows[2];   // horizontally resampled source rows, c * hstride each
  int64_t tags[2] = {-1, -1};   // which source row each buffer holds

  explicit Scratch(const Plan& p)
      : planes(p.simd ? static_cast<size_t>(p.c * p.plane_stride) : 0, 0),
        rows{std::vector<float>(static_cast<size_t>(p.c * p.hstride)),
             std::vector<float>(static_cast<size_t>(p.c * p.hstride))} {}
};

// One source row, interleaved, into c planar float rows of hstride (portable path).
void horizontal_scalar(const Plan& p, const uint8_t* __restrict src, float* __restrict dst) {
  const int32_t* i0 = p.cols.i0.data();
  const int32_t* i1 = p.cols.i1.data();
  const float* l0 = p.cols.l0.data();
  const float* l1 = p.cols.l1.data();
  const int64_t c = p.c;
  for (int64_t ch = 0; ch < c; ++ch) {
    float* __restrict out = dst + ch * p.hstride;
    for (int64_t x = 0; x < p.g.new_w; ++x)
      out[x] = l0[x] * static_cast<float>(src[i0[x] * c + ch]) + l1[x] * static_cast<float>(src[i1[x] * c + ch]);
  }
}

// One output row of one channel: a * wa + b * wb - 1, clamped to [-1, 1] (the reference's
// clamp to [0, 1] before * 2 - 1). The weights carry the 2 / 255.
inline void vertical_generic(const float* __restrict a, const float* __restrict b, float wa, float wb, int64_t n,
                             float* __restrict out) {
  for (int64_t x = 0; x < n; ++x) {
    const float v = a[x] * wa + b[x] * wb - 1.0f;
    out[x] = std::min(std::max(v, -1.0f), 1.0f);
  }
}

#ifdef FIBERTUNE_IMAGE_AVX2
template <int C>
FIBERTUNE_TARGET_AVX2 void deinterleave_fixed(const uint8_t* __restrict src, int64_t w, uint8_t* __restrict planes,
                                              int64_t stride) {
  for (int64_t x = 0; x < w; ++x)
    for (int k = 0; k < C; ++k) planes[k * stride + x] = src[x * C + k];
}

FIBERTUNE_TARGET_AVX2 void horizontal_avx2(const Plan& p, const uint8_t* __restrict src, uint8_t* __restrict planes,
                                           float* __restrict dst) {
  switch (p.c) {
    case 1: std::memcpy(planes, src, static_cast<size_t>(p.w)); break;
    case 3: deinterleave_fixed<3>(src, p.w, planes, p.plane_stride); break;
    case 4: deinterleave_fixed<4>(src, p.w, planes, p.plane_stride); break;
    default:
      for (int64_t x = 0; x < p.w; ++x)
        for (int64_t k = 0; k < p.c; ++k) planes[k * p.plane_stride + x] = src[x * p.c + k];
  }
  const int32_t* base = p.base.data();
  const uint8_t* m0 = p.mask0.data();
  const uint8_t* m1 = p.mask1.data();
  const float* w0 = p.w0.data();
  const float* w1 = p.w1.data();
  for (int64_t ch = 0; ch < p.c; ++ch) {
    const uint8_t* plane = planes + ch * p.plane_stride;
    float* out = dst + ch * p.hstride;
    for (int64_t q = 0; q < p.pairs; ++q) {
      const __m128i lo = _mm_loadu_si128(reinterpret_cast<const __m128i*>(plane + base[2 * q]));
      const __m128i hi = _mm_loadu_si128(reinterpret_cast<const __m128i*>(plane + base[2 * q + 1]));
      const __m256i window = _mm256_inserti128_si256(_mm256_castsi128_si256(lo), hi, 1);
      const __m256i a = _mm256_shuffle_epi8(window, _mm256_loadu_si256(reinterpret_cast<const __m256i*>(m0 + 32 * q)));
      const __m256i b = _mm256_shuffle_epi8(window, _mm256_loadu_si256(reinterpret_cast<const __m256i*>(m1 + 32 * q)));
      __m256 v = _mm256_mul_ps(_mm256_cvtepi32_ps(a), _mm256_loadu_ps(w0 + 8 * q));
      v = _mm256_fmadd_ps(_mm256_cvtepi32_ps(b), _mm256_loadu_ps(w1 + 8 * q), v);
      _mm256_storeu_ps(out + 8 * q, v);
    }
  }
}

// vertical_generic, 8 wide; with `stream`, aligned output goes around the cache (a batch of
// 224 x 224 float images is far larger than it, and is read next by someone else).
FIBERTUNE_TARGET_AVX2 void vertical_avx2(const float* __restrict a, const float* __restrict b, float wa, float wb,
                                         int64_t n, float* __restrict out, bool stream) {
  const __m256 va = _mm256_set1_ps(wa), vb = _mm256_set1_ps(wb);
  const __m256 lo = _mm256_set1_ps(-1.0f), hi = _mm256_set1_ps(1.0f);
  int64_t x = 0;
  if (stream && reinterpret_cast<uintptr_t>(out) % 32 == 0) {
    for (; x + 8 <= n; x += 8) {
      const __m256 v = _mm256_fmadd_ps(_mm256_loadu_ps(a + x), va, _mm256_fmadd_ps(_mm256_loadu_ps(b + x), vb, lo));
      _mm256_stream_ps(out + x, _mm256_min_ps(_mm256_max_ps(v, lo), hi));
    }
  } else {
    for (; x + 8 <= n; x += 8) {
      const __m256 v = _mm256_fmadd_ps(_mm256_loadu_ps(a + x), va, _mm256_fmadd_ps(_mm256_loadu_ps(b + x), vb, lo));
      _mm256_storeu_ps(out + x, _mm256_min_ps(_mm256_max_ps(v, lo), hi));
    }
  }
  vertical_generic(a + x, b + x, wa, wb, n - x, out + x);
}
#endif

// One image: src is h x w x c uint8, out c x size x size float.
void run_plan(const Plan& p, const uint8_t* src, float* out, Scratch& s, bool stream) {
  const int64_t size = p.size, plane = size * size, row_bytes = p.w * p.c;
  const Geometry& g = p.g;
  s.tags[0] = s.tags[1] = -1;
  const auto source_row = [&](int64_t r) -> const float* {
    const int slot = static_cast<int>(r & 1);  // the two rows an output row needs differ in parity
    float* buffer = s.rows[slot].data();
    if (s.tags[slot] != r) {
      const uint8_t* row = src + r * row_bytes;
#ifdef FIBERTUNE_IMAGE_AVX2
      if (p.simd) {
        horizontal_avx2(p, row, s.planes.data(), buffer);
      } else {
        horizontal_scalar(p, row, buffer);
      }
#else
      horizontal_scalar(p, row, buffer);
#endif
      s.tags[slot] = r;
    }
    return buffer;
  };
  constexpr float kUnit = 2.0f / 255.0f;
  for (int64_t ch = 0; ch < p.c; ++ch) {
    float* o = out + ch * plane;
    std::fill(o, o + g.top * size, -1.0f);
    std::fill(o + (g.top + g.new_h) * size, o + plane, -1.0f);
  }
  for (int64_t y = 0; y < g.new_h; ++y) {
    const auto k = static_cast<size_t>(y);
    const float* a = source_row(p.rows.i0[k]);
    const float* b = source_row(p.rows.i1[k]);
    const float wa = p.rows.l0[k] * kUnit, wb = p.rows.l1[k] * kUnit;
    for (int64_t ch = 0; ch < p.c; ++ch) {
      float* row = out + ch * plane + (g.top + y) * size;
      std::fill(row, row + g.left, -1.0f);
      std::fill(row + g.left + g.new_w, row + size, -1.0f);
      const float* ra = a + ch * p.hstride;
      const float* rb = b + ch * p.hstride;
#ifdef FIBERTUNE_IMAGE_AVX2
      if (p.avx2) {
        vertical_avx2(ra, rb, wa, wb, g.new_w, row + g.left, stream);
        continue;
      }
#endif
      vertical_generic(ra, rb, wa, wb, g.new_w, row + g.left);
    }
  }
#ifdef FIBERTUNE_IMAGE_AVX2
  if (stream) _mm_sfence();  // streamed stores are visible to other threads after this
#endif
}

// Whether an image of `floats` outputs is written with streaming stores: from 512 KB (one
// 224 x 224 RGB image is 588 KB) the output of a batch outgrows a core's cache, and whoever
// reads it (collation, the copy to the GPU) comes after many more images.
bool streams(int64_t floats) { return floats * static_cast<int64_t>(sizeof(float)) >= (int64_t{512} << 10); }

// The plan and buffers of this thread's last image shape, for callers that go one image at a
// time (loader workers): building them costs about as much as a tenth of an image.
struct Cached {
  ImageKernel kernel;
  Plan plan;
  Scratch scratch;
  Cached(int64_t h, int64_t w, int64_t c, int64_t size, ImageKernel k)
      : kernel(k), plan(h, w, c, size), scratch(plan) {}
};

Cached& cached(int64_t h, int64_t w, int64_t c, int64_t size) {
  thread_local std::unique_ptr<Cached> cache;
  const ImageKernel kernel = g_kernel.load(std::memory_order_relaxed);
  if (!cache || cache->kernel != kernel || cache->plan.h != h || cache->plan.w != w || cache->plan.c != c ||
      cache->plan.size != size)
    cache = std::make_unique<Cached>(h, w, c, size, kernel);
  return *cache;
}

}  // namespace

void set_image_kernel(ImageKernel kernel) { g_kernel.store(kernel); }
ImageKernel image_kernel() { return g_kernel.load(); }
bool image_kernel_has_simd() { return have_avx2(); }

void preprocess_uint8_hwc(const uint8_t* image, int64_t height, int64_t width, int64_t channels, int64_t size,
                          float* out) {
  Cached& c = cached(height, width, channels, size);
  run_plan(c.plan, image, out, c.scratch, streams(channels * size * size));
}

void pi05_image_preprocess(const torch::Tensor& images, int64_t size, torch::Tensor& out) {
  check(images.scalar_type() == torch::kByte && (images.dim() == 3 || images.dim() == 4), kWho,
        ": expected uint8 [H, W, C] or [B, H, W, C], got ", images.scalar_type(), " ", images.sizes());
  check(images.device().is_cpu(), kWho, ": expected a CPU tensor, got one on ", images.device());
  const bool batched = images.dim() == 4;
  const auto x = (batched ? images : images.unsqueeze(0)).contiguous();
  const int64_t n = x.size(0), h = x.size(1), w = x.size(2), c = x.size(3);
  Cached& cache = cached(h, w, c, size);
  const Plan& plan = cache.plan;
  const std::vector<int64_t> shape =
      batched ? std::vector<int64_t>{n, c, size, size} : std::vector<int64_t>{c, size, size};
  check(out.defined() && out.scalar_type() == torch::kFloat && out.device().is_cpu() && out.is_contiguous() &&
            out.sizes() == torch::IntArrayRef(shape),
        kWho, ": the output must be a contiguous float32 CPU tensor of shape ", torch::IntArrayRef(shape), ", got ",
        out.defined() ? out.toString() : std::string("an undefined tensor"), " ",
        out.defined() ? out.sizes() : torch::IntArrayRef{});
  const uint8_t* src = x.data_ptr<uint8_t>();
  float* dst = out.data_ptr<float>();
  const int64_t in_stride = h * w * c, out_stride = c * size * size;
  const bool stream = streams(out_stride);
  if (n == 1) {  // a loader worker's one image: no parallel region (and no OpenMP team) for it
    run_plan(plan, src, dst, cache.scratch, stream);
    return;
  }
  at::parallel_for(0, n, 1, [&](int64_t begin, int64_t end) {
    Scratch scratch(plan);
    for (int64_t i = begin; i < end; ++i) run_plan(plan, src + i * in_stride, dst + i * out_stride, scratch, stream);
  });
}

torch::Tensor pi05_image_preprocess(const torch::Tensor& images, int64_t size) {
  check(images.dim() == 3 || images.dim() == 4, kWho, ": expected uint8 [H, W, C] or [B, H, W, C], got ",
        images.scalar_type(), " ", images.sizes());
  check(size > 0, kWho, ": target size must be positive, got ", size);
  const int64_t c = images.size(-1);
  auto out = images.dim() == 4 ? torch::empty({images.size(0), c, size, size}, torch::kFloat)
                               : torch::empty({c, size, size}, torch::kFloat);
  pi05_image_preprocess(images, size, out);
  return out;
}

}  // namespace fibertune
