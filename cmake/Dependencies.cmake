# Finds what fibertune builds against. Required: LibTorch (Debian's libtorch-dev 1.13, or the
# LibTorch inside a PyTorch 2.x install via -DCMAKE_PREFIX_PATH=$(python3 -c 'import torch;
# print(torch.utils.cmake_prefix_path)')) and the header-only nlohmann-json and CLI11.
# Optional components say so in one line when absent and switch off cleanly.

find_package(Torch REQUIRED)
message(STATUS "fibertune: LibTorch ${Torch_VERSION} (${TORCH_INSTALL_PREFIX})")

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

# OpenBLAS: LibTorch's CPU BLAS on Debian (through the libblas.so.3 alternative). We also call
# its CBLAS syrk and LAPACK syevd directly for the symmetric kernels of the rank prior
# (src/nn/linalg.cpp); without it those kernels fall back to LibTorch's generic ops.
find_library(OPENBLAS_LIBRARY NAMES openblas)
find_path(CBLAS_INCLUDE cblas.h PATH_SUFFIXES openblas x86_64-linux-gnu/openblas-pthread)
if(OPENBLAS_LIBRARY AND CBLAS_INCLUDE)
  message(STATUS "fibertune: OpenBLAS ${OPENBLAS_LIBRARY} (direct syrk/syevd kernels on)")
  set(FIBERTUNE_HAVE_OPENBLAS ON)
else()
  message(STATUS "fibertune: OpenBLAS not found (Debian: libopenblas-dev); "
                 "symmetric kernels use LibTorch's generic ops")
  set(FIBERTUNE_HAVE_OPENBLAS OFF)
endif()

find_package(GTest QUIET)

find_package(Threads REQUIRED)
