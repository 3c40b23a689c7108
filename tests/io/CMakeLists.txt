fibertune_add_test(NAME io_test LABEL unit
  SOURCES safetensors_test.cpp safetensors_validation_test.cpp checkpoint_test.cpp png_test.cpp
  LIBS fibertune_base)

# Creates a sparse file over 4 GiB (skipped where the filesystem has no sparse files).
fibertune_add_test(NAME io_slow_test LABEL slow
  SOURCES large_file_test.cpp
  LIBS fibertune_base)

add_subdirectory(parquet)
add_subdirectory(numpy)
add_subdirectory(video)
add_subdirectory(hdf5)
