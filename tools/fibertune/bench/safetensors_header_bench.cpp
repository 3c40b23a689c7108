// The safetensors header parse at large tensor counts: `build/bench/safetensors_header_bench [N]`
// writes a file of N one-element tensors and times, side by side in one run,
//   - File::open: our header parse (a linear SAX pass for depth and duplicate keys, then
//     nlohmann's plain parse) and the per-tensor validation;
//   - the approach it replaced: nlohmann's callback parser tracking the keys of open objects,
//     which rescans each object as it closes and so grows quadratically with the tensor count.
// Prints one line per size with both times and their ratio.
#include <cstdio>
#include <cstring>
#include <fstream>
#include <set>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "bench/timing.h"
#include "core/temp_dir.h"
#include "io/safetensors.h"

namespace {

using Json = nlohmann::json;

std::string header_of(int64_t tensors) {
  std::string h = "{";
  for (int64_t i = 0; i < tensors; ++i) {
    if (i) h += ',';
    h += "\"layer." + std::to_string(i) + ".weight\":{\"dtype\":\"F32\",\"shape\":[1],\"data_offsets\":[";
    h += std::to_string(4 * i) + "," + std::to_string(4 * i + 4) + "]}";
  }
  h += "}";
  while (h.size() % 8 != 0) h += ' ';
  return h;
}

void write_file(const std::filesystem::path& path, const std::string& header, int64_t tensors) {
  std::ofstream out(path, std::ios::binary);
  const uint64_t size = header.size();
  out.write(reinterpret_cast<const char*>(&size), sizeof size);
  out << header << std::string(static_cast<size_t>(4 * tensors), '\0');
}

// The callback parse the header reader used before: duplicate keys tracked per open object.
size_t callback_parse(const std::string& text) {
  std::vector<std::set<std::string>> open_objects;
  const auto callback = [&](int, Json::parse_event_t event, Json& parsed) {
    if (event == Json::parse_event_t::object_start)
      open_objects.emplace_back();
    else if (event == Json::parse_event_t::object_end)
      open_objects.pop_back();
    else if (event == Json::parse_event_t::key)
      open_objects.back().insert(parsed.get<std::string>());
    return true;
  };
  return Json::parse(text, callback).size();
}

// Times both parsers on a header of `tensors` entries (the former one only when asked).
void time_both(const fibertune::TempDir& dir, int64_t tensors, bool with_former) {
  const std::string header = header_of(tensors);
  const auto path = dir.path() / (std::to_string(tensors) + ".safetensors");
  write_file(path, header, tensors);
  size_t opened = 0;
  const double ours =
      fibertune::bench::seconds([&] { opened = fibertune::safetensors::File::open(path).tensors().size(); });
  fmt::print("{:9} tensors, {:5.1f} MB: File::open {:7.3f} s", opened, header.size() / 1e6, ours);
  if (with_former) {
    const double former = fibertune::bench::seconds([&] { callback_parse(header); });
    fmt::print("   former callback parse {:7.3f} s   ratio {:5.1f}x\n", former, former / ours);
  } else {
    fmt::print("   former callback parse not run (quadratic: minutes)\n");
  }
}

}  // namespace

// The former parser is timed up to N/5 tensors (at 100k it takes minutes): its growth with N is
// the point, next to ours at the same sizes.
int main(int argc, char** argv) {
  std::setvbuf(stdout, nullptr, _IOLBF, BUFSIZ);
  const int64_t tensors = argc > 1 ? std::stoll(argv[1]) : 100'000;
  fibertune::TempDir dir("fibertune-header-bench");
  fmt::print("safetensors header parse (SAX check + plain parse + validation) vs nlohmann's callback parser\n");
  for (const int64_t n : {tensors / 20, tensors / 10, tensors / 5}) time_both(dir, n, true);
  time_both(dir, tensors, false);
  return 0;
}
