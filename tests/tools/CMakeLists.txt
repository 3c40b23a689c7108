fibertune_add_test(NAME cli_test LABEL unit
  SOURCES cli_test.cpp
  LIBS fibertune_ml)
target_precompile_headers(cli_test REUSE_FROM fibertune_ml)
add_dependencies(cli_test fibertune)
# `fibertune demo` end to end (needs the simulator).
if(TARGET fibertune_sim)
  fibertune_add_test(NAME demo_test LABEL unit
    SOURCES demo_test.cpp)
  add_dependencies(demo_test fibertune)
endif()
# The hostile-input corpus through the CLI under memory and time limits (torch-free harness).
fibertune_add_test(NAME hostile_corpus_test LABEL unit
  SOURCES hostile_corpus_test.cpp
  LIBS fibertune_base)
add_dependencies(hostile_corpus_test fibertune)
