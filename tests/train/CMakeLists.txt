# Tests of the training engine (src/train).

# Checkpoint layout, JSON, `last` / keep_last, interrupted writes and resolve_checkpoint.
fibertune_add_test(NAME checkpoint_test LABEL unit
  SOURCES checkpoint_test.cpp
  LIBS fibertune_train)
target_precompile_headers(checkpoint_test REUSE_FROM fibertune_ml)

# Data parallelism on c10d (world of one, the environment, two forked Gloo ranks) and the local
# launcher, which runs the test-only workers (one without LibTorch, so that it starts fast).
add_executable(distributed_test_worker distributed_test_worker.cpp)
add_executable(distributed_test_gloo_worker distributed_test_worker.cpp)
target_compile_definitions(distributed_test_gloo_worker PRIVATE FIBERTUNE_WORKER_WITH_TORCH=1)
target_link_libraries(distributed_test_gloo_worker PRIVATE fibertune_train)
target_precompile_headers(distributed_test_gloo_worker REUSE_FROM fibertune_ml)
fibertune_add_test(NAME distributed_test LABEL unit
  SOURCES distributed_test.cpp
  LIBS fibertune_train GTest::gmock)
target_precompile_headers(distributed_test REUSE_FROM fibertune_ml)
target_compile_definitions(distributed_test PRIVATE
  FIBERTUNE_DISTRIBUTED_WORKER="$<TARGET_FILE:distributed_test_worker>"
  FIBERTUNE_DISTRIBUTED_GLOO_WORKER="$<TARGET_FILE:distributed_test_gloo_worker>")
add_dependencies(distributed_test distributed_test_worker distributed_test_gloo_worker)

# The training engine's units: AdamW (parity with torch::optim::AdamW, resume, bfloat16) and the
# learning-rate schedules. One source per line: add yours below.
fibertune_add_test(NAME train_test LABEL unit
  SOURCES
    adamw_test.cpp
    lr_schedule_test.cpp
  LIBS fibertune_train)
target_precompile_headers(train_test REUSE_FROM fibertune_ml)
add_dependencies(checkpoint_test fibertune)  # runs `fibertune export`

# The trainer loop end to end on pi05-tiny (run files, exact resume, variants, the CLI, presets
# and the example configs in configs/); camera datasets need FFmpeg.
fibertune_add_test(NAME trainer_test LABEL unit
  SOURCES trainer_test.cpp
  LIBS fibertune_train)
target_precompile_headers(trainer_test REUSE_FROM fibertune_ml)
add_dependencies(trainer_test fibertune)
get_target_property(FIBERTUNE_TRAIN_HAS_FFMPEG fibertune_video FIBERTUNE_HAVE_FFMPEG)
if(FIBERTUNE_TRAIN_HAS_FFMPEG)
  target_compile_definitions(trainer_test PRIVATE FIBERTUNE_TEST_HAVE_VIDEO=1)
endif()
