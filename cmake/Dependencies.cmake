# Finds what fibertune builds against. Required: LibTorch (Debian's libtorch-dev 1.13, or the
# LibTorch inside a PyTorch 2.x install via -DCMAKE_PREFIX_PATH=$(python3 -c 'import torch;
# print(torch.utils.cmake_prefix_path)')), zlib, {fmt}, and the header-only nlohmann-json, CLI11
# and toml++. Optional components say so in one line when absent and switch off cleanly; with
# FIBERTUNE_MINIMAL they are all off.

# fibertune_component_off(<what> <library and its Debian packages>): the one-line message of an
# optional component that is off, because FIBERTUNE_MINIMAL says so or its library is missing.
function(fibertune_component_off what missing)
  if(FIBERTUNE_MINIMAL)
    message(STATUS "fibertune: ${what}: off (FIBERTUNE_MINIMAL)")
  else()
    message(STATUS "fibertune: ${what}: off (${missing} not found)")
  endif()
endfunction()

# fibertune_links_with_torch(<result> SOURCE <code> [INCLUDE <dir>] [DEFINE <name>]): whether
# <code> compiles and links against LibTorch, with <dir> on the include path and -D<name> (a
# backend's headers alone do not say whether this LibTorch was built with it, and some APIs
# move between releases). Quiet: the caller says the outcome in its own words.
function(fibertune_links_with_torch result)
  cmake_parse_arguments(PARSE_ARGV 1 arg "" "SOURCE;INCLUDE;DEFINE" "")
  include(CheckCXXSourceCompiles)
  set(CMAKE_REQUIRED_INCLUDES ${arg_INCLUDE})
  set(CMAKE_REQUIRED_DEFINITIONS "")
  if(arg_DEFINE)
    set(CMAKE_REQUIRED_DEFINITIONS -D${arg_DEFINE})
  endif()
  set(CMAKE_REQUIRED_LIBRARIES ${TORCH_LIBRARIES})
  set(CMAKE_REQUIRED_QUIET ON)
  check_cxx_source_compiles("${arg_SOURCE}" ${result})
  set(${result} ${${result}} PARENT_SCOPE)
endfunction()

# fibertune_find_system_library(<prefix> <header> <name>): <prefix>_INCLUDE and
# <prefix>_LIBRARY for the optional library lib<name>, and <prefix>_FOUND when both exist.
# FIBERTUNE_CODECS_ROOT (include/ and lib/) is searched first; a FIBERTUNE_MINIMAL build looks
# nowhere else and prefers the static lib<name>.a, since its host has no shared copy to load.
function(fibertune_find_system_library prefix header name)
  set(names ${name})
  set(only_root "")
  if(FIBERTUNE_MINIMAL)
    set(names lib${name}.a ${name})
    set(only_root NO_DEFAULT_PATH)
  endif()
  if(FIBERTUNE_CODECS_ROOT OR NOT FIBERTUNE_MINIMAL)
    find_path(${prefix}_INCLUDE ${header} HINTS ${FIBERTUNE_CODECS_ROOT}/include ${only_root})
    find_library(${prefix}_LIBRARY NAMES ${names} HINTS ${FIBERTUNE_CODECS_ROOT}/lib ${only_root})
  endif()
  if(${prefix}_INCLUDE AND ${prefix}_LIBRARY)
    set(${prefix}_FOUND ON PARENT_SCOPE)
  else()
    set(${prefix}_FOUND OFF PARENT_SCOPE)
  endif()
endfunction()

find_package(Torch REQUIRED)
message(STATUS "fibertune: LibTorch ${Torch_VERSION} (${TORCH_INSTALL_PREFIX})")

# zlib: PNG images, npz members, Parquet GZIP pages. A host without zlib1g-dev can point
# ZLIB_ROOT at a folder with include/zlib.h and lib/libz.a (docs/gpu.md).
find_package(ZLIB)
if(NOT ZLIB_FOUND)
  message(FATAL_ERROR "fibertune: zlib not found (Debian: zlib1g-dev; or -DZLIB_ROOT=<folder with "
                      "include/zlib.h and lib/libz.a>)")
endif()

# Header-only libraries: from the system, or from a folder given as FIBERTUNE_HEADERS_DIR
# (e.g. headers copied from a Debian machine onto a host that cannot install packages).
set(FIBERTUNE_HEADERS_DIR "" CACHE PATH "Extra include folder for header-only dependencies")
find_path(NLOHMANN_JSON_INCLUDE nlohmann/json.hpp HINTS ${FIBERTUNE_HEADERS_DIR})
find_path(CLI11_INCLUDE CLI/CLI.hpp HINTS ${FIBERTUNE_HEADERS_DIR})
if(NOT NLOHMANN_JSON_INCLUDE)
  message(FATAL_ERROR "fibertune: nlohmann/json.hpp not found (Debian: nlohmann-json3-dev)")
endif()
if(NOT CLI11_INCLUDE)
  message(FATAL_ERROR "fibertune: CLI/CLI.hpp not found (Debian: libcli11-dev)")
endif()
# toml++ (run configuration, src/core/config.cpp only) is header-only too.
find_path(TOMLPLUSPLUS_INCLUDE toml++/toml.h HINTS ${FIBERTUNE_HEADERS_DIR})
if(NOT TOMLPLUSPLUS_INCLUDE)
  message(FATAL_ERROR "fibertune: toml++/toml.h not found (Debian: libtomlplusplus-dev; header-only, "
                      "so a copy of its include folder can be given with -DFIBERTUNE_HEADERS_DIR)")
endif()
add_library(fibertune_headers INTERFACE)
target_include_directories(fibertune_headers SYSTEM INTERFACE ${NLOHMANN_JSON_INCLUDE} ${CLI11_INCLUDE})

# {fmt}: every number written with a format spec and every console line (fmt::format,
# fmt::print). The installed library (Debian: libfmt-dev) is linked; a host without the package
# gives a copy of its headers in FIBERTUNE_HEADERS_DIR (scripts/gpu_carry.sh), used header-only
# (FMT_HEADER_ONLY costs each including unit seconds of compile time, so only there).
# FIBERTUNE_FMT_FLAGS and FIBERTUNE_FMT_LINK say the same to the clang-built fuzzers.
if(FIBERTUNE_HEADERS_DIR AND EXISTS "${FIBERTUNE_HEADERS_DIR}/fmt/format.h")
  target_include_directories(fibertune_headers SYSTEM INTERFACE ${FIBERTUNE_HEADERS_DIR})
  target_compile_definitions(fibertune_headers INTERFACE FMT_HEADER_ONLY)
  set(FIBERTUNE_FMT_FLAGS -DFMT_HEADER_ONLY -idirafter ${FIBERTUNE_HEADERS_DIR})
  set(FIBERTUNE_FMT_LINK "")
  message(STATUS "fibertune: {fmt} from ${FIBERTUNE_HEADERS_DIR}/fmt (header-only)")
else()
  find_package(fmt QUIET CONFIG)
  if(NOT TARGET fmt::fmt)
    message(FATAL_ERROR "fibertune: {fmt} not found (Debian: libfmt-dev; or a copy of its fmt/ headers in "
                        "-DFIBERTUNE_HEADERS_DIR)")
  endif()
  target_link_libraries(fibertune_headers INTERFACE fmt::fmt)
  get_target_property(_fmt_include fmt::fmt INTERFACE_INCLUDE_DIRECTORIES)
  set(FIBERTUNE_FMT_FLAGS -DFMT_SHARED -idirafter ${_fmt_include})
  set(FIBERTUNE_FMT_LINK $<TARGET_LINKER_FILE:fmt::fmt>)
  message(STATUS "fibertune: {fmt} ${fmt_VERSION} (linked)")
endif()
# LibTorch's required flags (a PyTorch wheel's _GLIBCXX_USE_CXX11_ABI) on every target, torch-free
# ones included: they share std::string and friends with the torch targets they link into.
separate_arguments(FIBERTUNE_TORCH_CXX_FLAGS UNIX_COMMAND "${TORCH_CXX_FLAGS}")
target_compile_options(fibertune_headers INTERFACE ${FIBERTUNE_TORCH_CXX_FLAGS})

# OpenBLAS: LibTorch's CPU BLAS on Debian (through the libblas.so.3 alternative). We also call
# its CBLAS syrk and LAPACK syevd directly for the symmetric kernels of the rank prior
# (src/nn/linalg.cpp); without it those kernels fall back to LibTorch's generic ops.
set(FIBERTUNE_HAVE_OPENBLAS OFF)
if(NOT FIBERTUNE_MINIMAL)
  find_library(OPENBLAS_LIBRARY NAMES openblas)
  find_path(CBLAS_INCLUDE cblas.h PATH_SUFFIXES openblas x86_64-linux-gnu/openblas-pthread)
endif()
if(OPENBLAS_LIBRARY AND CBLAS_INCLUDE)
  message(STATUS "fibertune: OpenBLAS ${OPENBLAS_LIBRARY} (direct syrk/syevd kernels on)")
  set(FIBERTUNE_HAVE_OPENBLAS ON)
else()
  fibertune_component_off("OpenBLAS syrk/syevd kernels (LibTorch's generic ops instead)"
                          "OpenBLAS (Debian: libopenblas-dev)")
endif()

find_package(GTest QUIET)

find_package(Threads REQUIRED)
