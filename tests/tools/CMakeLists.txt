fibertune_add_test(NAME cli_test LABEL unit
  SOURCES cli_test.cpp
  LIBS fibertune_ml)
target_precompile_headers(cli_test REUSE_FROM fibertune_ml)
add_dependencies(cli_test fibertune)
