cmake_minimum_required(VERSION 3.25)
project(fibertune VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(FIBERTUNE_BUILD_TESTS "Build the GoogleTest suite" ON)
option(FIBERTUNE_BUILD_FUZZERS "Build libFuzzer harnesses (needs clang)" ON)
option(FIBERTUNE_WERROR "Treat warnings as errors" OFF)
# The configuration of a GPU host that cannot install packages (CMakePresets.json "minimal",
# docs/gpu.md): LibTorch (with its c10d backends), zlib and the header-only libraries alone;
# every other optional component (video, HDF5, Parquet's SNAPPY/ZSTD, the simulator, the
# tokenizer, serve, OpenBLAS) is off. Cameras then come from LeRobot `image` (PNG) features.
option(FIBERTUNE_MINIMAL "Build with LibTorch, zlib and header-only libraries alone" OFF)

find_package(Git QUIET)
set(FIBERTUNE_GIT_REVISION "unknown")
if(GIT_FOUND)
  execute_process(COMMAND ${GIT_EXECUTABLE} rev-parse --short HEAD
                  WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}
                  OUTPUT_VARIABLE FIBERTUNE_GIT_REVISION OUTPUT_STRIP_TRAILING_WHITESPACE
                  ERROR_QUIET)
  if(NOT FIBERTUNE_GIT_REVISION)
    set(FIBERTUNE_GIT_REVISION "unknown")
  endif()
endif()

list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
include(Dependencies)

add_compile_options(-Wall -Wextra -Wno-unused-parameter)
if(FIBERTUNE_WERROR)
  add_compile_options(-Werror)
endif()

add_subdirectory(src)
add_subdirectory(tools/fibertune)

if(FIBERTUNE_BUILD_TESTS)
  if(GTest_FOUND)
    enable_testing()
    add_subdirectory(tests)
  else()
    message(STATUS "fibertune: GoogleTest not found (Debian: libgtest-dev); tests are off")
  endif()
endif()

if(FIBERTUNE_BUILD_FUZZERS)
  add_subdirectory(fuzz)
endif()
