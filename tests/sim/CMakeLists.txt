# Tests of src/sim. Without the simulator there is nothing to test here; the CLI tests check
# that `fibertune sim` says it was not built.
if(NOT TARGET fibertune_sim)
  return()
endif()
fibertune_add_test(NAME sim_test LABEL unit
  SOURCES sim_test.cpp
  LIBS fibertune_sim)
fibertune_add_test(NAME sim_record_test LABEL unit
  SOURCES record_test.cpp
  LIBS fibertune_sim_record fibertune_eval)
target_precompile_headers(sim_record_test REUSE_FROM fibertune_ml)
add_dependencies(sim_record_test fibertune)
fibertune_add_test(NAME sim_slow_test LABEL slow
  SOURCES expert_ceiling_test.cpp
  LIBS fibertune_eval)
target_precompile_headers(sim_slow_test REUSE_FROM fibertune_ml)
