# The bench subcommands' measurements (fibertune_bench) and the stand-alone benchmarks.
add_subdirectory(bench)

add_executable(fibertune
  main.cpp
  model_cmd.cpp
  model_bench_cmd.cpp
  model_bench_optim_cmd.cpp
  model_dump_cmd.cpp
  dataset_cmd.cpp
  dataset_convert_cmd.cpp
  compare_cmd.cpp
  demo_cmd.cpp
  demo_pretrain_cmd.cpp
  experiment_options.cpp
  diagnose_cmd.cpp
  eval_cmd.cpp
  export_cmd.cpp
  objective_cmd.cpp
  planned.cpp
  serve_cmd.cpp
  sim_cmd.cpp
  tensor_dump.cpp
  train_cmd.cpp
)
target_include_directories(fibertune PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR}
                           ${PROJECT_SOURCE_DIR})
# `fibertune demo` trains with configs/pi05_mini_pickplace.toml, built into the binary so that the
# demo runs from any directory and the documented config is the one it uses.
set(FIBERTUNE_DEMO_CONFIG ${PROJECT_SOURCE_DIR}/configs/pi05_mini_pickplace.toml)
set(FIBERTUNE_BASE_CONFIG ${PROJECT_SOURCE_DIR}/configs/pi05_mini_source.toml)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${FIBERTUNE_DEMO_CONFIG} ${FIBERTUNE_BASE_CONFIG})
file(READ ${FIBERTUNE_DEMO_CONFIG} FIBERTUNE_DEMO_TOML)
file(READ ${FIBERTUNE_BASE_CONFIG} FIBERTUNE_BASE_TOML)
configure_file(demo_config.h.in ${CMAKE_CURRENT_BINARY_DIR}/demo_config.h @ONLY)
target_link_libraries(fibertune PRIVATE fibertune_bench fibertune_train fibertune_models fibertune_ml)
target_precompile_headers(fibertune REUSE_FROM fibertune_ml)
# The pick-place benchmark (src/sim) is optional: sim_cmd.cpp and eval_cmd.cpp say so when absent.
if(TARGET fibertune_sim)
  target_sources(fibertune PRIVATE demo_stages.cpp experiment.cpp)
  target_link_libraries(fibertune PRIVATE fibertune_sim_record fibertune_eval fibertune_pretrain fibertune_report)
  set_source_files_properties(sim_cmd.cpp eval_cmd.cpp demo_pretrain_cmd.cpp experiment_options.cpp PROPERTIES
                              COMPILE_DEFINITIONS FIBERTUNE_HAVE_SIM=1)
else()
  target_link_libraries(fibertune PRIVATE fibertune_eval)
endif()
# `serve` and `eval --server` (src/serve) are optional: without Boost.Beast and msgpack-cxx they
# say so.
if(TARGET fibertune_serve)
  target_link_libraries(fibertune PRIVATE fibertune_serve)
  set_property(SOURCE serve_cmd.cpp eval_cmd.cpp APPEND PROPERTY COMPILE_DEFINITIONS FIBERTUNE_HAVE_SERVE=1)
endif()
