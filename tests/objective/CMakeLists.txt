fibertune_add_test(NAME objective_test LABEL unit
  SOURCES
    reference_vectors_test.cpp
    gradient_check_test.cpp
    properties_test.cpp
    probe_test.cpp
    schedule_test.cpp
    objective_test.cpp
  LIBS fibertune_ml)
target_precompile_headers(objective_test REUSE_FROM fibertune_ml)

fibertune_add_test(NAME objective_slow_test LABEL slow
  SOURCES large_spectrum_test.cpp
  LIBS fibertune_ml)
target_precompile_headers(objective_slow_test REUSE_FROM fibertune_ml)
