add_executable(fibertune
  main.cpp
  dataset_cmd.cpp
  dataset_convert_cmd.cpp
  diagnose_cmd.cpp
  objective_cmd.cpp
  planned.cpp
  tensor_dump.cpp
)
target_include_directories(fibertune PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR})
target_link_libraries(fibertune PRIVATE fibertune_bench fibertune_ml)
target_precompile_headers(fibertune REUSE_FROM fibertune_ml)
