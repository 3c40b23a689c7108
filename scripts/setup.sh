#!/usr/bin/env bash
# Installs the Debian 12 packages fibertune needs and builds it in Release.
# Idempotent: re-running only installs what is missing and rebuilds what changed.
# Usage: scripts/setup.sh [build-dir]   (default: build)
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build_dir="${1:-$repo/build}"

packages=(
  build-essential cmake ninja-build pkg-config git
  libtorch-dev libopenblas-dev          # LibTorch 1.13 and a fast BLAS/LAPACK under it
  nlohmann-json3-dev libcli11-dev       # header-only: JSON, command line
  libfmt-dev                            # {fmt}: formatted numbers and console lines
  libtomlplusplus-dev                   # header-only: TOML run configs (src/core/config.cpp)
  libgloo-dev                           # Gloo headers for c10d's CPU backend (src/train/distributed)
  libsnappy-dev libzstd-dev zlib1g-dev  # parquet page codecs, npz
  libavformat-dev libavcodec-dev libavutil-dev libswscale-dev  # video (dav1d, SVT-AV1, x264)
  python3-av                            # PyAV, the reference in `fibertune dataset bench`
  libhdf5-dev                           # LIBERO demos
  libmujoco-dev libosmesa6-dev libegl-dev  # the embedded pick-place benchmark, headless
  libsentencepiece-dev sentencepiece    # pi0.5's tokenizer (spm_train rebuilds the tiny one)
  libboost-dev libmsgpack-cxx-dev       # header-only: `fibertune serve` (Boost.Beast websocket, msgpack)
  python3-websockets python3-msgpack python3-numpy  # an independent openpi-protocol peer in the tests
  libgtest-dev libgmock-dev
  libzip-dev                            # the tests write .npz archives with an independent ZIP writer
  clang libclang-rt-14-dev              # libFuzzer harness (optional component)
)

sudo_cmd=()
if [[ $(id -u) -ne 0 ]]; then
  command -v sudo >/dev/null || { echo "setup.sh: error: run as root or install sudo" >&2; exit 1; }
  sudo_cmd=(sudo)
fi

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "setup.sh: installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  "${sudo_cmd[@]}" apt-get update -q
  "${sudo_cmd[@]}" apt-get install -y -q --no-install-recommends "${missing[@]}"
else
  echo "setup.sh: all packages present"
fi

# Optional: an independent parquet reader (hyparquet, npm) for the cross-check test, which is
# reported as skipped without it. Failure here (no npm, no registry) is not fatal.
parquet_fixtures="$repo/tests/fixtures/parquet"
if [[ ! -d "$parquet_fixtures/node_modules/hyparquet" ]]; then
  if command -v npm >/dev/null &&
     (cd "$parquet_fixtures" && npm install --silent --no-save --no-package-lock hyparquet@1.33.0); then
    echo "setup.sh: installed hyparquet for the parquet cross-check"
  else
    echo "setup.sh: npm or its registry unavailable; the parquet cross-check will be skipped"
  fi
fi

generator=()
[[ -f "$build_dir/CMakeCache.txt" ]] || generator=(-G Ninja)
cmake -S "$repo" -B "$build_dir" "${generator[@]}" -DCMAKE_BUILD_TYPE=Release
cmake --build "$build_dir" --parallel "$(nproc)"
echo "setup.sh: built $build_dir/tools/fibertune/fibertune"
