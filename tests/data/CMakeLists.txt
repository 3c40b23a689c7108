fibertune_add_test(NAME data_test LABEL unit
  SOURCES normalize_test.cpp image_transforms_test.cpp stats_test.cpp lerobot_info_test.cpp
  LIBS fibertune_data)
target_precompile_headers(data_test REUSE_FROM fibertune_ml)
