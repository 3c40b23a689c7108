# Tests of src/eval (an in-memory Env; no simulator needed).
fibertune_add_test(NAME eval_test LABEL unit
  SOURCES eval_test.cpp compare_test.cpp policy_source_test.cpp
  LIBS fibertune_eval)
target_precompile_headers(eval_test REUSE_FROM fibertune_ml)
# A trained checkpoint as an evaluation policy: replays a recorded episode, so it needs the
# simulator (and the CLI for `fibertune eval --checkpoint`).
if(TARGET fibertune_sim)
  fibertune_add_test(NAME model_policy_test LABEL unit
    SOURCES model_policy_test.cpp
    LIBS fibertune_eval fibertune_sim_record)
  target_precompile_headers(model_policy_test REUSE_FROM fibertune_ml)
  add_dependencies(model_policy_test fibertune)
endif()
