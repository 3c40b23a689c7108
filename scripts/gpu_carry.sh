#!/usr/bin/env bash
# Prepares the folder a GPU host without packages needs to build and check fibertune
# (docs/gpu.md): copies of what Debian installed here, and a small pick-place dataset whose
# cameras are PNG `image` features (the minimal build reads no video).
#
#   scripts/gpu_carry.sh [DIR]      (default: .carry, git-ignored; about 6 MB)
#
# Needs this machine's full build (scripts/setup.sh) for `fibertune sim record`.
#   DIR/headers/       nlohmann/, CLI/, toml++/, fmt/ -> -DFIBERTUNE_HEADERS_DIR ({fmt} header-only)
#   DIR/zlib/          include/zlib.h, lib/libz.a    -> -DZLIB_ROOT (when the host lacks zlib.h)
#   DIR/codecs/        include/snappy-c.h, zstd.h; lib/libsnappy.a, libzstd.a (LeRobot's parquet
#                      files are SNAPPY-compressed)  -> -DFIBERTUNE_CODECS_ROOT
#   DIR/sentencepiece/ include/, lib/libsentencepiece.so (dlopen()ed; needs only the C++ runtime)
#                                                    -> -DFIBERTUNE_SENTENCEPIECE_ROOT
#   DIR/data/pickplace_png/  4 expert episodes, 64 x 64 front and wrist cameras, PNG in parquet
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
dir="${1:-$repo/.carry}"
fibertune="${FIBERTUNE:-$repo/build/tools/fibertune/fibertune}"
lib=/usr/lib/x86_64-linux-gnu

[[ -x "$fibertune" ]] || { echo "gpu_carry: $fibertune not built (run scripts/setup.sh)" >&2; exit 1; }
for f in /usr/include/nlohmann/json.hpp /usr/include/CLI/CLI.hpp /usr/include/toml++/toml.h /usr/include/fmt/format.h /usr/include/zlib.h \
         "$lib/libz.a" /usr/include/snappy-c.h "$lib/libsnappy.a" /usr/include/zstd.h /usr/include/zstd_errors.h \
         "$lib/libzstd.a" /usr/include/sentencepiece_processor.h "$lib/libsentencepiece.so.0"; do
  [[ -e "$f" ]] || { echo "gpu_carry: $f is missing (run scripts/setup.sh)" >&2; exit 1; }
done

rm -rf "$dir.partial"
mkdir -p "$dir.partial"/{headers,zlib/include,zlib/lib,codecs/include,codecs/lib,sentencepiece/include,sentencepiece/lib,data}
cp -r /usr/include/nlohmann /usr/include/CLI /usr/include/toml++ /usr/include/fmt "$dir.partial/headers/"
cp /usr/include/zlib.h /usr/include/zconf.h "$dir.partial/zlib/include/"
cp "$lib/libz.a" "$dir.partial/zlib/lib/"
cp /usr/include/snappy-c.h /usr/include/zstd.h /usr/include/zstd_errors.h "$dir.partial/codecs/include/"
cp "$lib/libsnappy.a" "$lib/libzstd.a" "$dir.partial/codecs/lib/"
cp /usr/include/sentencepiece_processor.h "$dir.partial/sentencepiece/include/"
cp -L "$lib/libsentencepiece.so.0" "$dir.partial/sentencepiece/lib/libsentencepiece.so.0"
ln -s libsentencepiece.so.0 "$dir.partial/sentencepiece/lib/libsentencepiece.so"
"$fibertune" sim record --episodes 4 --colors yellow,orange,purple,green --size 64 --cameras image \
  --out "$dir.partial/data/pickplace_png"
"$fibertune" dataset verify "$dir.partial/data/pickplace_png"

rm -rf "$dir"
mv "$dir.partial" "$dir"
du -sh "$dir"
echo "gpu_carry: wrote $dir"
