#include "png_image.h"

#include <zlib.h>

#include <cstdlib>
#include <fstream>
#include <iterator>
#include <stdexcept>
#include <string>

namespace fibertune::testing {
namespace {

uint32_t be32(const uint8_t* p) { return uint32_t(p[0]) << 24 | uint32_t(p[1]) << 16 | uint32_t(p[2]) << 8 | p[3]; }

std::vector<uint8_t> inflate_all(const std::vector<uint8_t>& in, size_t expected, const std::string& name) {
  std::vector<uint8_t> out(expected);
  z_stream z{};
  if (inflateInit(&z) != Z_OK) throw std::runtime_error(name + ": inflateInit failed");
  z.next_in = const_cast<Bytef*>(in.data());
  z.avail_in = static_cast<uInt>(in.size());
  z.next_out = out.data();
  z.avail_out = static_cast<uInt>(out.size());
  const int rc = inflate(&z, Z_FINISH);
  inflateEnd(&z);
  if (rc != Z_STREAM_END || z.total_out != expected) throw std::runtime_error(name + ": bad image data");
  return out;
}

// PNG's Paeth predictor (ref: PNG specification, section 9.4).
uint8_t paeth(int a, int b, int c) {
  const int p = a + b - c, pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - c);
  return static_cast<uint8_t>(pa <= pb && pa <= pc ? a : pb <= pc ? b : c);
}

}  // namespace

RgbImage read_png(const std::filesystem::path& path) {
  const std::string name = path.string();
  std::ifstream f(path, std::ios::binary);
  const std::vector<uint8_t> data((std::istreambuf_iterator<char>(f)), {});
  static const uint8_t kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (data.size() < 33 || !std::equal(kSignature, kSignature + 8, data.begin()))
    throw std::runtime_error(name + ": not a PNG file");
  RgbImage img;
  int channels = 0;
  std::vector<uint8_t> idat;
  for (size_t at = 8; at + 12 <= data.size();) {
    const uint32_t length = be32(&data[at]);
    const std::string type(reinterpret_cast<const char*>(&data[at + 4]), 4);
    if (at + 12 + length > data.size()) throw std::runtime_error(name + ": truncated chunk " + type);
    const uint8_t* body = &data[at + 8];
    if (type == "IHDR") {
      img.width = static_cast<int>(be32(body));
      img.height = static_cast<int>(be32(body + 4));
      const int depth = body[8], colour = body[9], interlace = body[12];
      channels = colour == 0 ? 1 : colour == 2 ? 3 : colour == 6 ? 4 : 0;
      if (depth != 8 || channels == 0 || interlace != 0)
        throw std::runtime_error(name + ": only 8-bit grey/RGB/RGBA non-interlaced PNGs are read");
    } else if (type == "IDAT") {
      idat.insert(idat.end(), body, body + length);
    } else if (type == "IEND") {
      break;
    }
    at += 12 + length;
  }
  if (channels == 0 || img.width <= 0 || img.height <= 0) throw std::runtime_error(name + ": no image header");
  const size_t stride = static_cast<size_t>(img.width) * channels;
  const auto raw = inflate_all(idat, (stride + 1) * img.height, name);
  std::vector<uint8_t> pixels(stride * img.height);
  for (int y = 0; y < img.height; ++y) {
    const uint8_t filter = raw[y * (stride + 1)];
    const uint8_t* in = &raw[y * (stride + 1) + 1];
    uint8_t* row = &pixels[y * stride];
    const uint8_t* up = y > 0 ? &pixels[(y - 1) * stride] : nullptr;
    for (size_t i = 0; i < stride; ++i) {
      const int a = i >= static_cast<size_t>(channels) ? row[i - channels] : 0;
      const int b = up ? up[i] : 0;
      const int c = up && i >= static_cast<size_t>(channels) ? up[i - channels] : 0;
      const int pred = filter == 0 ? 0 : filter == 1 ? a : filter == 2 ? b : filter == 3 ? (a + b) / 2
                     : filter == 4 ? paeth(a, b, c) : -1;
      if (pred < 0) throw std::runtime_error(name + ": unknown scanline filter");
      row[i] = static_cast<uint8_t>(in[i] + pred);
    }
  }
  img.rgb.resize(static_cast<size_t>(img.width) * img.height * 3);
  for (size_t p = 0; p < static_cast<size_t>(img.width) * img.height; ++p)
    for (int k = 0; k < 3; ++k) img.rgb[p * 3 + k] = pixels[p * channels + (channels == 1 ? 0 : k)];
  return img;
}

}  // namespace fibertune::testing
