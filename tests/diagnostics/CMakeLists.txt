fibertune_add_test(NAME diagnostics_test LABEL unit
  SOURCES diagnostics_test.cpp
  LIBS fibertune_ml)
target_precompile_headers(diagnostics_test REUSE_FROM fibertune_ml)
