// The video library of a build without FFmpeg: every constructor throws, saying so. The other
// members cannot be reached (there is no object to call them on) but must exist to link.
#include "core/error.h"
#include "io/video/decoder.h"
#include "io/video/writer.h"

namespace fibertune::video {
namespace {

[[noreturn]] void not_built(const std::filesystem::path& path) {
  fail(path.string(),
       ": video support was not built (fibertune was configured without FFmpeg; Debian: "
       "libavformat-dev libavcodec-dev libavutil-dev libswscale-dev)");
}

}  // namespace

class Decoder::Impl {};
class Writer::Impl {};

Decoder::Decoder(const std::filesystem::path& path, DecoderOptions) { not_built(path); }
Decoder::~Decoder() = default;
Decoder::Decoder(Decoder&&) noexcept = default;
Decoder& Decoder::operator=(Decoder&&) noexcept = default;
const StreamInfo& Decoder::info() const { not_built({}); }
Frame Decoder::frame_at(double, double) { not_built({}); }
double Decoder::frame_at(double, std::span<uint8_t>, double) { not_built({}); }
std::vector<Frame> Decoder::frames_at(std::span<const double>, double) { not_built({}); }
void Decoder::frames_at(std::span<const double>, std::span<uint8_t>, double) { not_built({}); }

Writer::Writer(const std::filesystem::path& path, int, int, WriterOptions) { not_built(path); }
Writer::~Writer() = default;
Writer::Writer(Writer&&) noexcept = default;
Writer& Writer::operator=(Writer&&) noexcept = default;
void Writer::write(std::span<const uint8_t>) { not_built({}); }
void Writer::close() { not_built({}); }
const std::string& Writer::encoder() const { not_built({}); }
int64_t Writer::frames_written() const { not_built({}); }
int64_t Writer::bytes_written() const { not_built({}); }

}  // namespace fibertune::video
