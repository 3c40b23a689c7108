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
fibertune_find_system_library(SNAPPY snappy-c.h snappy)
fibertune_find_system_library(ZSTD zstd.h zstd)
foreach(codec SNAPPY ZSTD)
  string(TOLOWER ${codec} name)
  if(${codec}_FOUND)
    set_property(SOURCE compression.cpp APPEND PROPERTY COMPILE_DEFINITIONS FIBERTUNE_HAVE_${codec}=1)
    target_include_directories(fibertune_parquet SYSTEM PRIVATE ${${codec}_INCLUDE})
    target_link_libraries(fibertune_parquet PRIVATE ${${codec}_LIBRARY})
  else()
    fibertune_component_off("parquet ${codec} pages" "lib${name} (Debian: lib${name}-dev, or FIBERTUNE_CODECS_ROOT)")
  endif()
endforeach()

# GZIP pages: zlib is required (cmake/Dependencies.cmake).
target_link_libraries(fibertune_parquet PRIVATE ZLIB::ZLIB)
