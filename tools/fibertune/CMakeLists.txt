add_executable(fibertune
  main.cpp
  model_cmd.cpp
  model_bench_cmd.cpp
  dataset_cmd.cpp
  dataset_convert_cmd.cpp
  diagnose_cmd.cpp
  eval_cmd.cpp
  objective_cmd.cpp
  planned.cpp
  sim_cmd.cpp
  tensor_dump.cpp
)
target_include_directories(fibertune PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR})
target_link_libraries(fibertune PRIVATE fibertune_bench fibertune_models fibertune_ml)
target_precompile_headers(fibertune REUSE_FROM fibertune_ml)
# The pick-place benchmark (src/sim) is optional: sim_cmd.cpp and eval_cmd.cpp say so when absent.
if(TARGET fibertune_sim)
  target_link_libraries(fibertune PRIVATE fibertune_sim_record fibertune_eval)
  set_source_files_properties(sim_cmd.cpp eval_cmd.cpp PROPERTIES COMPILE_DEFINITIONS FIBERTUNE_HAVE_SIM=1)
else()
  target_link_libraries(fibertune PRIVATE fibertune_eval)
endif()
