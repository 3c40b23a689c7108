# fibertune_data: the data layer — normalisation, image transforms, LeRobot datasets, sources
# (LIBERO, CALVIN) and the training loader.
add_library(fibertune_data STATIC
  augment.cpp
  batch_hash.cpp
  delta_actions.cpp
  delta_dims.cpp
  episode.cpp
  image_transforms.cpp
  lerobot/columns.cpp
  lerobot/dataset.cpp
  lerobot/episode_stats.cpp
  lerobot/info.cpp
  lerobot/tables.cpp
  lerobot/verify.cpp
  lerobot/writer.cpp
  loader.cpp
  loader_state.cpp
  norm_mode.cpp
  normalize.cpp
  sampler.cpp
  sources/calvin.cpp
  sources/convert.cpp
  sources/episode_source.cpp
  sources/lerobot_v21.cpp
  sources/libero.cpp
  split.cpp
  stats.cpp
)
target_link_libraries(fibertune_data PUBLIC fibertune_ml fibertune_parquet fibertune_video fibertune_numpy fibertune_hdf5)
target_precompile_headers(fibertune_data REUSE_FROM fibertune_ml)
# Torch-free files (the checkpoint fuzzer compiles them without LibTorch) skip its header.
set_source_files_properties(delta_dims.cpp loader_state.cpp norm_mode.cpp PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
# The loader looks up OpenMP's per-thread thread count at run time (dlsym).
target_link_libraries(fibertune_data PRIVATE ${CMAKE_DL_LIBS})
