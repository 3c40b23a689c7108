# fibertune_train: the training engine (optimiser, schedules, checkpoints, data parallelism,
# the trainer loop).
add_library(fibertune_train STATIC
  adamw.cpp
  checkpoint.cpp
  distributed.cpp
  launch.cpp
  lr_schedule.cpp
  policy_source.cpp
  processor_settings.cpp
  train_config.cpp
  trainer.cpp
  training_progress.cpp
  validation.cpp
)
target_link_libraries(fibertune_train PUBLIC fibertune_models fibertune_data fibertune_ml)
target_precompile_headers(fibertune_train REUSE_FROM fibertune_ml)
# Torch-free (the checkpoint fuzzer compiles them without LibTorch): no precompiled torch header.
set_source_files_properties(processor_settings.cpp training_progress.cpp PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
# The fused AdamW pass vectorises its sqrt only when sqrt need not set errno (v >= 0 always).
set_source_files_properties(adamw.cpp PROPERTIES COMPILE_OPTIONS -fno-math-errno)
# run.json records the revision (a per-file definition keeps the shared precompiled header).
set_source_files_properties(trainer.cpp PROPERTIES
  COMPILE_DEFINITIONS "FIBERTUNE_GIT_REVISION=\"${FIBERTUNE_GIT_REVISION}\"")
# Data parallelism: which c10d backends this LibTorch offers (per-file definitions).
include(c10d.cmake)
