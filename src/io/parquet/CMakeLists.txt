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

if(NOT FIBERTUNE_MINIMAL)
  find_path(SNAPPY_INCLUDE snappy-c.h)
  find_library(SNAPPY_LIBRARY NAMES snappy)
  find_path(ZSTD_INCLUDE zstd.h)
  find_library(ZSTD_LIBRARY NAMES zstd)
endif()
if(SNAPPY_INCLUDE AND SNAPPY_LIBRARY)
  set_property(SOURCE compression.cpp APPEND PROPERTY COMPILE_DEFINITIONS FIBERTUNE_HAVE_SNAPPY=1)
  target_include_directories(fibertune_parquet SYSTEM PRIVATE ${SNAPPY_INCLUDE})
  target_link_libraries(fibertune_parquet PRIVATE ${SNAPPY_LIBRARY})
else()
  fibertune_component_off("parquet SNAPPY pages" "libsnappy (Debian: libsnappy-dev)")
endif()

if(ZSTD_INCLUDE AND ZSTD_LIBRARY)
  set_property(SOURCE compression.cpp APPEND PROPERTY COMPILE_DEFINITIONS FIBERTUNE_HAVE_ZSTD=1)
  target_include_directories(fibertune_parquet SYSTEM PRIVATE ${ZSTD_INCLUDE})
  target_link_libraries(fibertune_parquet PRIVATE ${ZSTD_LIBRARY})
else()
  fibertune_component_off("parquet ZSTD pages" "libzstd (Debian: libzstd-dev)")
endif()

# GZIP pages: zlib is required (cmake/Dependencies.cmake).
target_link_libraries(fibertune_parquet PRIVATE ZLIB::ZLIB)
