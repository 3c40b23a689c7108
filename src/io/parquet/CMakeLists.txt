# fibertune_parquet: our own Parquet reader and writer (no Arrow). The page codecs come from
# optional system libraries; each one missing switches that codec off with a one-line message,
# and reading such a page then fails with an error naming the file, column and codec.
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

find_path(SNAPPY_INCLUDE snappy-c.h)
find_library(SNAPPY_LIBRARY NAMES snappy)
if(SNAPPY_INCLUDE AND SNAPPY_LIBRARY)
  set_property(SOURCE compression.cpp APPEND PROPERTY COMPILE_DEFINITIONS FIBERTUNE_HAVE_SNAPPY=1)
  target_include_directories(fibertune_parquet SYSTEM PRIVATE ${SNAPPY_INCLUDE})
  target_link_libraries(fibertune_parquet PRIVATE ${SNAPPY_LIBRARY})
else()
  message(STATUS "fibertune: libsnappy not found (Debian: libsnappy-dev); parquet SNAPPY pages are off")
endif()

find_path(ZSTD_INCLUDE zstd.h)
find_library(ZSTD_LIBRARY NAMES zstd)
if(ZSTD_INCLUDE AND ZSTD_LIBRARY)
  set_property(SOURCE compression.cpp APPEND PROPERTY COMPILE_DEFINITIONS FIBERTUNE_HAVE_ZSTD=1)
  target_include_directories(fibertune_parquet SYSTEM PRIVATE ${ZSTD_INCLUDE})
  target_link_libraries(fibertune_parquet PRIVATE ${ZSTD_LIBRARY})
else()
  message(STATUS "fibertune: libzstd not found (Debian: libzstd-dev); parquet ZSTD pages are off")
endif()

find_package(ZLIB QUIET)
if(ZLIB_FOUND)
  set_property(SOURCE compression.cpp APPEND PROPERTY COMPILE_DEFINITIONS FIBERTUNE_HAVE_ZLIB=1)
  target_link_libraries(fibertune_parquet PRIVATE ZLIB::ZLIB)
else()
  message(STATUS "fibertune: zlib not found (Debian: zlib1g-dev); parquet GZIP pages are off")
endif()
