// libFuzzer harness for the path-template formatter (format_path_template in
// src/data/lerobot/info.cpp), which expands Python str.format templates from a dataset's
// info.json. Every input must expand or be refused with fibertune::Error, and an expansion may
// not be longer than the template plus 20 digits (the width limit) or a string field per
// placeholder: a template cannot make fibertune build a path of gigabytes.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "core/error.h"
#include "data/lerobot/info.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string pattern(reinterpret_cast<const char*>(data), size);
  const std::string key = "observation.images.top";
  try {
    const auto path = fibertune::format_path_template(
        pattern, {{"episode_chunk", 0}, {"episode_index", -7}, {"chunk_index", 999}, {"file_index", 1000000}},
        {{"video_key", key}});
    size_t fields = 0;
    for (char c : pattern) fields += c == '{';
    if (path.size() > pattern.size() + fields * (20 + key.size())) std::abort();
  } catch (const fibertune::Error&) {}
  return 0;
}
