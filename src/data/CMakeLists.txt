# fibertune_data: the data layer — normalisation, image transforms, LeRobot datasets, sources
# (LIBERO, CALVIN) and the training loader.
add_library(fibertune_data STATIC
  episode.cpp
  image_transforms.cpp
  lerobot_info.cpp
  normalize.cpp
  stats.cpp
)
target_link_libraries(fibertune_data PUBLIC fibertune_ml fibertune_parquet fibertune_video)
target_precompile_headers(fibertune_data REUSE_FROM fibertune_ml)
