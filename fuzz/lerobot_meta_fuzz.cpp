// libFuzzer harness for a LeRobot dataset's meta files (src/data/lerobot/info.cpp and the bounded
// JSON reader under it, src/core/json_file.cpp): the input is written to a file and read as
// meta/info.json, then as a .jsonl table, and every path template the info names is expanded
// with typical fields. Every input must be read or refused with fibertune::Error; a crash, a
// sanitizer report, an escaping exception or an allocation past -rss_limit_mb is a bug.
// Invariant: an expanded template is no longer than the template plus 20 digits per field (the
// width limit), so a file cannot make a path of gigabytes. Seeds (fuzz/lerobot_meta_seeds) are
// the v2.1 fixture's info.json and hand-written variants.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "core/error.h"
#include "core/json_file.h"
#include "data/lerobot/info.h"

namespace {

const std::filesystem::path& scratch() {
  static const auto path =
      std::filesystem::temp_directory_path() / ("fibertune_meta_fuzz_" + std::to_string(::getpid()) + ".json");
  return path;
}

void expand(const std::string& pattern) {
  if (pattern.empty()) return;
  try {
    const auto path = fibertune::format_path_template(
        pattern, {{"episode_chunk", 0}, {"episode_index", 7}, {"chunk_index", 3}, {"file_index", 12}},
        {{"video_key", "observation.images.top"}});
    if (path.size() > pattern.size() + 20 * 8 + 64) std::abort();  // amplification past the width limit
  } catch (const fibertune::Error&) {}
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  {
    std::ofstream out(scratch(), std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  }
  try {
    const auto info = fibertune::read_lerobot_info(scratch());
    expand(info.data_path);
    expand(info.video_path);
  } catch (const fibertune::Error&) {}
  try {
    (void)fibertune::read_jsonl_file(scratch());
  } catch (const fibertune::Error&) {}
  return 0;
}
