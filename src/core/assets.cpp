#include "core/assets.h"

#include <cstdlib>
#include <string>

#include "core/error.h"

#ifndef FIBERTUNE_SOURCE_ASSETS_DIR
#error "FIBERTUNE_SOURCE_ASSETS_DIR must be defined (src/CMakeLists.txt sets it on this file)"
#endif

namespace fibertune {
namespace {

const std::filesystem::path kSourceAssets = FIBERTUNE_SOURCE_ASSETS_DIR;

// $FIBERTUNE_ASSETS, or empty when unset or empty.
std::filesystem::path env_assets() {
  const char* value = std::getenv(kAssetsEnv);
  return value != nullptr && *value != '\0' ? std::filesystem::path(value) : std::filesystem::path();
}

}  // namespace

std::filesystem::path assets_dir() {
  const auto env = env_assets();
  return env.empty() ? kSourceAssets : env;
}

std::filesystem::path asset_path(std::string_view relative) {
  const std::filesystem::path rel(relative);
  check(!rel.empty() && rel.is_relative(), "asset path '", relative, "' must be relative to the assets folder");
  for (const auto& part : rel) {
    check(part != "..", "asset path '", relative, "' must not leave the assets folder ('..')");
  }
  const auto env = env_assets();
  const auto path = (env.empty() ? kSourceAssets : env) / rel;
  std::error_code ec;
  if (std::filesystem::is_regular_file(path, ec)) return path;
  if (env.empty()) {
    fail("asset '", relative, "' not found in the source tree's assets ", kSourceAssets.string(), " (", kAssetsEnv,
         " is unset; set it to a folder holding a copy of assets/)");
  }
  fail("asset '", relative, "' not found in ", kAssetsEnv, "=", env.string(), " (the source tree's assets ",
       kSourceAssets.string(), " are used when ", kAssetsEnv, " is unset)");
}

}  // namespace fibertune
