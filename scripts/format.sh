#!/usr/bin/env bash
# Formats the C++ sources with the repository's .clang-format (clang-format 14, Debian's
# clang-format package), or with --check lists the files that are not formatted and fails.
#
#   scripts/format.sh            rewrite in place
#   scripts/format.sh --check    change nothing; exit 1 if any file would change
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
command -v clang-format >/dev/null || { echo "format.sh: clang-format not found (Debian: clang-format)" >&2; exit 1; }

mapfile -t files < <(git ls-files 'src/*.cpp' 'src/*.h' 'tools/*.cpp' 'tools/*.h' 'tests/*.cpp' 'tests/*.h' \
                                  'fuzz/*.cpp' 'fuzz/*.h' | grep -v '^tests/fixtures/')
if [[ "${1:-}" == "--check" ]]; then
  clang-format --dry-run -Werror "${files[@]}"
else
  clang-format -i "${files[@]}"
fi
