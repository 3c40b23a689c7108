// Small files shipped in the source tree's assets/ (the tiny tokenizer, the simulator scene, the
// tiny teacher and base policy of the embedded benchmark), found at run time.
//
// An installed or relocated binary points FIBERTUNE_ASSETS at a copy of the assets/ folder;
// otherwise the path of the source tree the binary was built from is used (fixed at build time,
// so a build directory works without any setup).
#pragma once

#include <filesystem>
#include <string_view>

namespace fibertune {

// The environment variable that overrides the assets folder.
inline constexpr const char* kAssetsEnv = "FIBERTUNE_ASSETS";

// The assets folder in use: $FIBERTUNE_ASSETS when set and non-empty, else the source tree's
// assets/ (the folder need not exist).
std::filesystem::path assets_dir();

// The existing file `relative` (e.g. "tokenizer/tiny.model") below assets_dir(). When
// FIBERTUNE_ASSETS is set it alone is searched (an explicit setting never falls back silently).
// Throws fibertune::Error when `relative` is empty, absolute or climbs out with "..", and, in one
// line naming both places (the folder searched and the other one), when the file is missing.
std::filesystem::path asset_path(std::string_view relative);

}  // namespace fibertune
