# fibertune_parquet: our own Parquet reader and writer (no Arrow). GZIP pages use zlib; SNAPPY and
# ZSTD come from optional system libraries, each one missing switches that codec off with a
# one-line message, and reading such a page then fails with an error naming the file, column
# and codec.
add_library(fibertune_parquet STATIC
  budget.cpp
  chunk_reader.cpp
  compression.cpp
  delta.cpp
  metadata.cpp
  plain.cpp
  reader.cpp
  rle.cpp
  schema.cpp
  thrift_compact.cpp
  types.cpp
  writer.cpp
)
target_link_libraries(fibertune_parquet PUBLIC fibertune_base)

# LeRobot's data files are SNAPPY-compressed (pyarrow's default), so a host without the packages
# wants copies: FIBERTUNE_CODECS_ROOT (include/ and lib/, static libraries preferred; what
# scripts/gpu_carry.sh writes) is the only place a FIBERTUNE_MINIMAL build looks.
set(FIBERTUNE_CODECS_ROOT "" CACHE PATH "Folder with include/ and lib/ holding copies of libsnappy and libzstd")
if(FIBERTUNE_MINIMAL)
  if(FIBERTUNE_CODECS_ROOT)
    find_path(SNAPPY_INCLUDE snappy-c.h HINTS ${FIBERTUNE_CODECS_ROOT}/include NO_DEFAULT_PATH)
    find_library(SNAPPY_LIBRARY NAMES libsnappy.a snappy HINTS ${FIBERTUNE_CODECS_ROOT}/lib NO_DEFAULT_PATH)
    find_path(ZSTD_INCLUDE zstd.h HINTS ${FIBERTUNE_CODECS_ROOT}/include NO_DEFAULT_PATH)
    find_library(ZSTD_LIBRARY NAMES libzstd.a zstd HINTS ${FIBERTUNE_CODECS_ROOT}/lib NO_DEFAULT_PATH)
  endif()
else()
  find_path(SNAPPY_INCLUDE snappy-c.h HINTS ${FIBERTUNE_CODECS_ROOT}/include)
  find_library(SNAPPY_LIBRARY NAMES snappy HINTS ${FIBERTUNE_CODECS_ROOT}/lib)
  find_path(ZSTD_INCLUDE zstd.h HINTS ${FIBERTUNE_CODECS_ROOT}/include)
  find_library(ZSTD_LIBRARY NAMES zstd HINTS ${FIBERTUNE_CODECS_ROOT}/lib)
endif()
if(SNAPPY_INCLUDE AND SNAPPY_LIBRARY)
  set_property(SOURCE compression.cpp APPEND PROPERTY COMPILE_DEFINITIONS FIBERTUNE_HAVE_SNAPPY=1)
  target_include_directories(fibertune_parquet SYSTEM PRIVATE ${SNAPPY_INCLUDE})
  target_link_libraries(fibertune_parquet PRIVATE ${SNAPPY_LIBRARY})
else()
  fibertune_component_off("parquet SNAPPY pages" "libsnappy (Debian: libsnappy-dev, or FIBERTUNE_CODECS_ROOT)")
endif()

if(ZSTD_INCLUDE AND ZSTD_LIBRARY)
  set_property(SOURCE compression.cpp APPEND PROPERTY COMPILE_DEFINITIONS FIBERTUNE_HAVE_ZSTD=1)
  target_include_directories(fibertune_parquet SYSTEM PRIVATE ${ZSTD_INCLUDE})
  target_link_libraries(fibertune_parquet PRIVATE ${ZSTD_LIBRARY})
else()
  fibertune_component_off("parquet ZSTD pages" "libzstd (Debian: libzstd-dev, or FIBERTUNE_CODECS_ROOT)")
endif()

# GZIP pages: zlib is required (cmake/Dependencies.cmake).
target_link_libraries(fibertune_parquet PRIVATE ZLIB::ZLIB)
