fibertune_add_test(NAME data_test LABEL unit
  SOURCES normalize_test.cpp image_transforms_test.cpp augment_test.cpp stats_test.cpp lerobot_info_test.cpp
  LIBS fibertune_data)
target_precompile_headers(data_test REUSE_FROM fibertune_ml)

fibertune_add_test(NAME loader_test LABEL unit
  SOURCES loader_test.cpp loader_lerobot_test.cpp sampler_test.cpp split_test.cpp delta_actions_test.cpp
    batch_hash_test.cpp
  LIBS fibertune_data)
target_precompile_headers(loader_test REUSE_FROM fibertune_ml)
# The LeRobot writer and reader: camera round trips need FFmpeg (property of fibertune_video).
get_target_property(FIBERTUNE_DATA_HAS_FFMPEG fibertune_video FIBERTUNE_HAVE_FFMPEG)
fibertune_add_test(NAME lerobot_test LABEL unit
  SOURCES lerobot_writer_test.cpp lerobot_dataset_test.cpp lerobot_v21_test.cpp lerobot_image_test.cpp
  LIBS fibertune_data)
target_precompile_headers(lerobot_test REUSE_FROM fibertune_ml)
if(FIBERTUNE_DATA_HAS_FFMPEG)
  target_compile_definitions(lerobot_test PRIVATE FIBERTUNE_TEST_HAVE_VIDEO=1)
  target_compile_definitions(loader_test PRIVATE FIBERTUNE_TEST_HAVE_VIDEO=1)
endif()

# LIBERO / CALVIN / LeRobot v2.1 sources and their conversion. The LIBERO variants are written
# through libhdf5's C API, so they are compiled only when fibertune_hdf5 has it.
fibertune_add_test(NAME sources_test LABEL unit
  SOURCES sources_test.cpp
  LIBS fibertune_data PkgConfig::LIBZIP)
target_precompile_headers(sources_test REUSE_FROM fibertune_ml)
get_target_property(FIBERTUNE_SOURCES_HDF5 fibertune_hdf5 FIBERTUNE_HAVE_HDF5)
get_target_property(FIBERTUNE_SOURCES_HDF5_LIB fibertune_hdf5 FIBERTUNE_HDF5_TARGET)
if(FIBERTUNE_SOURCES_HDF5 AND TARGET "${FIBERTUNE_SOURCES_HDF5_LIB}")
  target_link_libraries(sources_test PRIVATE ${FIBERTUNE_SOURCES_HDF5_LIB})
  target_compile_definitions(sources_test PRIVATE FIBERTUNE_TEST_HAVE_HDF5=1)
endif()
if(FIBERTUNE_DATA_HAS_FFMPEG)
  target_compile_definitions(sources_test PRIVATE FIBERTUNE_TEST_HAVE_VIDEO=1)
endif()
fibertune_add_test(NAME dataset_cli_test LABEL unit
  SOURCES dataset_cli_test.cpp
  LIBS fibertune_data)
target_precompile_headers(dataset_cli_test REUSE_FROM fibertune_ml)
add_dependencies(dataset_cli_test fibertune)
if(FIBERTUNE_DATA_HAS_FFMPEG)
  target_compile_definitions(dataset_cli_test PRIVATE FIBERTUNE_TEST_HAVE_VIDEO=1)
endif()
