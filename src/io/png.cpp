#include "io/png.h"

#include <zlib.h>

#include <algorithm>
#include <array>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <memory>

#include "core/error.h"
#include "core/limits.h"

namespace fibertune::png {
namespace {

constexpr std::array<uint8_t, 8> kSignature = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};

uint32_t be32(const uint8_t* p) {
  return uint32_t{p[0]} << 24 | uint32_t{p[1]} << 16 | uint32_t{p[2]} << 8 | uint32_t{p[3]};
}

void put_be32(std::string& out, uint32_t v) {
  for (int shift = 24; shift >= 0; shift -= 8) out.push_back(static_cast<char>((v >> shift) & 0xff));
}

uint32_t crc_of(const uint8_t* data, size_t n, uint32_t crc = 0) {
  return static_cast<uint32_t>(::crc32(crc, data, static_cast<uInt>(n)));
}

// Channels per pixel of a colour type at bit depth 8 (section 11.2.2), 0 for an unknown one.
int channels_of(int colour_type) {
  switch (colour_type) {
    case 0: return 1;  // grey
    case 2: return 3;  // RGB
    case 3: return 1;  // palette index
    case 4: return 2;  // grey + alpha
    case 6: return 4;  // RGBA
    default: return 0;
  }
}

struct Header {
  int64_t width = 0, height = 0;
  int colour_type = 0, channels = 0;
};

Header read_header(const uint8_t* body, uint32_t length, const std::string& name) {
  check(length == 13, name, ": IHDR chunk of ", length, " bytes, expected 13");
  Header h;
  h.width = be32(body);
  h.height = be32(body + 4);
  const int depth = body[8], compression = body[10], filter = body[11], interlace = body[12];
  h.colour_type = body[9];
  h.channels = channels_of(h.colour_type);
  check(h.width > 0 && h.height > 0 && h.width < (int64_t{1} << 31) && h.height < (int64_t{1} << 31), name,
        ": image size ", h.width, "x", h.height, " is invalid");
  check(static_cast<uint64_t>(h.width * h.height) <= limits().video_max_pixels, name, ": image of ", h.width, "x",
        h.height, " pixels is larger than allowed", limit_hint("video_max_pixels"));
  check(h.channels > 0, name, ": unknown colour type ", h.colour_type);
  check(depth == 8, name, ": bit depth ", depth, " is not supported (only 8-bit PNGs are read)");
  check(compression == 0 && filter == 0, name, ": unknown compression or filter method");
  check(interlace == 0, name, ": interlaced PNGs are not supported");
  return h;
}

// Inflates the zlib stream of the IDAT chunks into exactly `size` bytes.
std::vector<uint8_t> inflate_exact(const std::vector<uint8_t>& in, size_t size, const std::string& name) {
  check(in.size() < (size_t{1} << 32) && size < (size_t{1} << 32), name, ": image data too large");
  std::vector<uint8_t> out(size + 1);  // one spare byte to see data beyond the image
  z_stream z{};
  check(inflateInit(&z) == Z_OK, name, ": cannot initialise zlib");
  const std::unique_ptr<z_stream, int (*)(z_stream*)> end(&z, inflateEnd);
  z.next_in = const_cast<Bytef*>(in.data());
  z.avail_in = static_cast<uInt>(in.size());
  z.next_out = out.data();
  z.avail_out = static_cast<uInt>(out.size());
  const int status = inflate(&z, Z_FINISH);
  check(z.total_out <= size, name, ": image data holds more than ", size, " bytes");
  check(status == Z_STREAM_END, name, ": corrupt or truncated image data (", z.msg ? z.msg : "zlib error", ")");
  check(z.total_out == size, name, ": image data holds ", z.total_out, " bytes, expected ", size);
  out.resize(size);
  return out;
}

// The Paeth predictor (section 9.4).
int paeth(int a, int b, int c) {
  const int p = a + b - c, pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - c);
  return pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
}

// Undoes the scanline filters (section 9) of `raw` ([height, 1 + stride]) into [height, stride].
std::vector<uint8_t> unfilter(const std::vector<uint8_t>& raw, const Header& h, const std::string& name) {
  const size_t bpp = static_cast<size_t>(h.channels);
  const size_t stride = static_cast<size_t>(h.width) * bpp;
  std::vector<uint8_t> pixels(stride * static_cast<size_t>(h.height));
  const std::vector<uint8_t> zeros(stride, 0);
  for (int64_t y = 0; y < h.height; ++y) {
    const uint8_t filter = raw[static_cast<size_t>(y) * (stride + 1)];
    const uint8_t* in = &raw[static_cast<size_t>(y) * (stride + 1) + 1];
    uint8_t* row = &pixels[static_cast<size_t>(y) * stride];
    const uint8_t* up = y > 0 ? row - stride : zeros.data();
    check(filter <= 4, name, ": row ", y, " has unknown filter type ", int{filter});
    for (size_t i = 0; i < stride; ++i) {
      const int a = i >= bpp ? row[i - bpp] : 0;
      const int b = up[i];
      const int c = i >= bpp ? up[i - bpp] : 0;
      const int prediction = filter == 0   ? 0
                             : filter == 1 ? a
                             : filter == 2 ? b
                             : filter == 3 ? (a + b) / 2
                                           : paeth(a, b, c);
      row[i] = static_cast<uint8_t>(in[i] + prediction);
    }
  }
  return pixels;
}

std::vector<uint8_t> to_rgb(const std::vector<uint8_t>& pixels, const Header& h, const std::vector<uint8_t>& palette,
                            const std::string& name) {
  const size_t n = static_cast<size_t>(h.width * h.height);
  std::vector<uint8_t> rgb(n * 3);
  const size_t c = static_cast<size_t>(h.channels);
  for (size_t p = 0; p < n; ++p) {
    uint8_t* out = &rgb[p * 3];
    const uint8_t* in = &pixels[p * c];
    if (h.colour_type == 3) {
      check(size_t{in[0]} * 3 + 2 < palette.size(), name, ": pixel ", p, " uses palette entry ", int{in[0]}, " of ",
            palette.size() / 3);
      std::copy_n(&palette[size_t{in[0]} * 3], 3, out);
    } else if (c <= 2) {
      std::fill_n(out, 3, in[0]);  // grey, grey + alpha
    } else {
      std::copy_n(in, 3, out);  // RGB, RGBA
    }
  }
  return rgb;
}

}  // namespace

Image decode(std::span<const uint8_t> bytes, const std::string& name) {
  check(bytes.size() >= kSignature.size() && std::equal(kSignature.begin(), kSignature.end(), bytes.begin()), name,
        ": not a PNG file");
  Header h;
  bool have_header = false, have_end = false;
  std::vector<uint8_t> palette, idat;
  for (size_t at = kSignature.size(); at < bytes.size() && !have_end;) {
    check(bytes.size() - at >= 12, name, ": truncated chunk at byte ", at);
    const uint32_t length = be32(&bytes[at]);
    const std::string type(reinterpret_cast<const char*>(&bytes[at + 4]), 4);
    check(length <= bytes.size() - at - 12, name, ": chunk ", type, " at byte ", at, " runs past the end of the file");
    const uint8_t* body = &bytes[at + 8];
    check(crc_of(&bytes[at + 4], length + 4) == be32(body + length), name, ": chunk ", type, " at byte ", at,
          " fails its CRC");
    check(have_header || type == "IHDR", name, ": the first chunk is ", type, ", not IHDR");
    if (type == "IHDR") {
      check(!have_header, name, ": more than one IHDR chunk");
      h = read_header(body, length, name);
      have_header = true;
    } else if (type == "PLTE") {
      check(length % 3 == 0 && length <= 768, name, ": PLTE chunk of ", length, " bytes");
      palette.assign(body, body + length);
    } else if (type == "IDAT") {
      idat.insert(idat.end(), body, body + length);
    } else if (type == "IEND") {
      have_end = true;
    } else {
      // ref: section 5.4 — an unknown critical chunk (upper-case first letter) means the image
      // cannot be shown correctly; ancillary ones may be skipped.
      check(type[0] & 0x20, name, ": unknown critical chunk ", type);
    }
    at += size_t{length} + 12;
  }
  check(have_header, name, ": no IHDR chunk");
  check(have_end, name, ": truncated (no IEND chunk)");
  check(h.colour_type != 3 || !palette.empty(), name, ": palette image without a PLTE chunk");
  const size_t stride = static_cast<size_t>(h.width) * static_cast<size_t>(h.channels);
  const auto raw = inflate_exact(idat, (stride + 1) * static_cast<size_t>(h.height), name);
  Image image;
  image.width = h.width;
  image.height = h.height;
  image.rgb = to_rgb(unfilter(raw, h, name), h, palette, name);
  return image;
}

Image read_file(const std::filesystem::path& path) {
  const std::string name = path.string();
  std::error_code ec;
  check(std::filesystem::is_regular_file(path, ec), name, ": not a regular file");
  std::ifstream file(path, std::ios::binary);
  check(file.good(), name, ": cannot open");
  const std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(file)), {});
  return decode(bytes, name);
}

std::string encode(std::span<const uint8_t> rgb, int64_t width, int64_t height) {
  check(width > 0 && height > 0 && rgb.size() == static_cast<size_t>(width * height * 3), "png: ", rgb.size(),
        " bytes do not make a ", width, "x", height, " RGB image");
  const size_t stride = static_cast<size_t>(width) * 3;
  std::vector<uint8_t> raw((stride + 1) * static_cast<size_t>(height));
  for (int64_t y = 0; y < height; ++y) {
    uint8_t* out = &raw[static_cast<size_t>(y) * (stride + 1)];
    const uint8_t* row = &rgb[static_cast<size_t>(y) * stride];
    out[0] = 1;  // Sub: the difference to the pixel on the left
    for (size_t i = 0; i < stride; ++i) out[1 + i] = static_cast<uint8_t>(row[i] - (i >= 3 ? row[i - 3] : 0));
  }
  uLongf packed_size = compressBound(static_cast<uLong>(raw.size()));
  std::vector<uint8_t> packed(packed_size);
  check(
      compress2(packed.data(), &packed_size, raw.data(), static_cast<uLong>(raw.size()), Z_DEFAULT_COMPRESSION) == Z_OK,
      "png: zlib compression failed");
  packed.resize(packed_size);

  std::string out(kSignature.begin(), kSignature.end());
  const auto chunk = [&out](const char* type, const uint8_t* body, size_t length) {
    put_be32(out, static_cast<uint32_t>(length));
    const size_t start = out.size();
    out.append(type, 4);
    if (length > 0) out.append(reinterpret_cast<const char*>(body), length);
    put_be32(out, crc_of(reinterpret_cast<const uint8_t*>(&out[start]), length + 4));
  };
  std::string header;
  put_be32(header, static_cast<uint32_t>(width));
  put_be32(header, static_cast<uint32_t>(height));
  header += std::string{'\x08', '\x02', '\0', '\0', '\0'};  // depth 8, RGB, deflate, filter 0, no interlace
  chunk("IHDR", reinterpret_cast<const uint8_t*>(header.data()), header.size());
  chunk("IDAT", packed.data(), packed.size());
  chunk("IEND", nullptr, 0);
  return out;
}

}  // namespace fibertune::png
