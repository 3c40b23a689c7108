# fibertune_train: the training engine (optimiser, schedules, checkpoints, data parallelism,
# the trainer loop).
add_library(fibertune_train STATIC
  lr_schedule.cpp
)
target_link_libraries(fibertune_train PUBLIC fibertune_models fibertune_data fibertune_ml)
target_precompile_headers(fibertune_train REUSE_FROM fibertune_ml)
