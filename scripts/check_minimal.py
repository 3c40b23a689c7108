#!/usr/bin/env python3
"""Keeps the FIBERTUNE_MINIMAL configuration (a GPU host's: LibTorch, zlib, header-only
libraries) compiling, at a fraction of a second build's cost.

Configures the minimal build in WORK, then compiles with -fsyntax-only exactly the translation
units whose compile command differs from the reference (full) build's: the files whose code or
include paths change with the optional components. Every other file compiles the same in both.

Usage: check_minimal.py --source ROOT --reference BUILD/compile_commands.json --work DIR
                        [--jobs N] [-- extra cmake arguments]
Exit status 0 when the minimal configuration configures and every differing unit compiles.
"""
import argparse
import concurrent.futures
import json
import os
import re
import shlex
import subprocess
import sys
import time


def normalised(entry, build_dir):
    """The compile command without its object path and with the build folder abstracted."""
    command = entry["command"].replace(build_dir, "@BUILD")
    return re.sub(r" -o \S+", "", command)


def load(path, build_dir):
    with open(path) as f:
        return {e["file"]: (e, normalised(e, build_dir)) for e in json.load(f)}


def syntax_only(entry):
    """The entry's command as a syntax check: no object, no precompiled header."""
    words = shlex.split(entry["command"])
    out, skip = [], False
    for i, w in enumerate(words):
        if skip:
            skip = False
            continue
        if w in ("-o", "-include") and i + 1 < len(words):
            # The precompiled header belongs to the build; without it the unit includes its
            # headers itself, which checks the same code.
            skip = True
            continue
        if w in ("-c", "-Winvalid-pch"):
            continue
        out.append(w)
    return out + ["-fsyntax-only"]


def check(entry):
    start = time.monotonic()
    result = subprocess.run(syntax_only(entry), cwd=entry["directory"], capture_output=True, text=True)
    return entry["file"], result.returncode, result.stderr, time.monotonic() - start


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--source", required=True)
    parser.add_argument("--reference", required=True, help="compile_commands.json of the full build")
    parser.add_argument("--work", required=True)
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    args, cmake_args = parser.parse_known_args()
    cmake_args = [a for a in cmake_args if a != "--"]

    configure = ["cmake", "-S", args.source, "-B", args.work, "-G", "Ninja", "-DCMAKE_BUILD_TYPE=Release",
                 "-DFIBERTUNE_MINIMAL=ON", "-DFIBERTUNE_BUILD_TESTS=OFF", "-DFIBERTUNE_BUILD_FUZZERS=OFF",
                 "-DCMAKE_EXPORT_COMPILE_COMMANDS=ON"] + cmake_args
    result = subprocess.run(configure, capture_output=True, text=True)
    if result.returncode != 0:
        sys.stdout.write(result.stdout + result.stderr)
        print("check_minimal: the minimal configuration does not configure")
        return 1
    for line in result.stdout.splitlines():
        if "fibertune:" in line:
            print(line)

    reference_dir = os.path.dirname(os.path.abspath(args.reference))
    reference = load(args.reference, reference_dir)
    minimal = load(os.path.join(args.work, "compile_commands.json"), os.path.abspath(args.work))
    differing = [entry for path, (entry, command) in sorted(minimal.items())
                 if not path.endswith("cmake_pch.hxx.cxx") and reference.get(path, (None, None))[1] != command]
    print(f"check_minimal: {len(differing)} of {len(minimal)} translation units compile differently; checking them")

    failures = 0
    with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for path, code, stderr, seconds in pool.map(check, differing):
            name = os.path.relpath(path, args.source)
            print(f"  {'ok  ' if code == 0 else 'FAIL'} {name} ({seconds:.0f} s)")
            if code != 0:
                failures += 1
                sys.stdout.write(stderr)
    if failures:
        print(f"check_minimal: {failures} translation unit(s) fail in the minimal configuration")
        return 1
    print("check_minimal: the minimal configuration compiles")
    return 0


if __name__ == "__main__":
    sys.exit(main())
