# Measurements shipped as `fibertune ... bench` subcommands (one run, side by side, same threads),
# and three stand-alone ones beside them. Sources include "bench/..." from the CLI's folder.
add_library(fibertune_bench STATIC model_bench.cpp objective_bench.cpp optim_bench.cpp radio_bench.cpp
  train_bench.cpp video_bench.cpp)
target_include_directories(fibertune_bench PRIVATE ${PROJECT_SOURCE_DIR}/tools/fibertune)
target_link_libraries(fibertune_bench PUBLIC fibertune_ml fibertune_models fibertune_data fibertune_video fibertune_train)
target_precompile_headers(fibertune_bench REUSE_FROM fibertune_ml)
# The simulator benchmark exists only when the simulator does (sim_cmd.cpp checks the same).
if(TARGET fibertune_sim)
  target_sources(fibertune_bench PRIVATE sim_bench.cpp)
  target_link_libraries(fibertune_bench PUBLIC fibertune_sim fibertune_eval)
endif()
# The serve benchmark exists only when src/serve does (serve_cmd.cpp checks the same).
if(TARGET fibertune_serve)
  target_sources(fibertune_bench PRIVATE serve_bench.cpp)
  target_link_libraries(fibertune_bench PUBLIC fibertune_serve)
endif()
# Gradient all-reduce on local Gloo ranks, bucketed vs per tensor:
# build/tools/fibertune/bench/distributed_bench.
add_executable(distributed_bench distributed_bench.cpp)
target_include_directories(distributed_bench PRIVATE ${PROJECT_SOURCE_DIR}/tools/fibertune)
target_link_libraries(distributed_bench PRIVATE fibertune_train)
target_precompile_headers(distributed_bench REUSE_FROM fibertune_ml)
# The safetensors header parse at 100k tensors, ours vs nlohmann's callback parser:
# build/tools/fibertune/bench/safetensors_header_bench [N].
add_executable(safetensors_header_bench safetensors_header_bench.cpp)
target_include_directories(safetensors_header_bench PRIVATE ${PROJECT_SOURCE_DIR}/tools/fibertune)
target_link_libraries(safetensors_header_bench PRIVATE fibertune_base)
# The pi0.5 train step against an eager PyTorch transcription (pi05_eager.py, a python3 script
# with Debian's python3-torch) reads pi05_mid.json from this folder.
