# Tests of src/eval (an in-memory Env; no simulator needed).
fibertune_add_test(NAME eval_test LABEL unit
  SOURCES eval_test.cpp
  LIBS fibertune_eval)
target_precompile_headers(eval_test REUSE_FROM fibertune_ml)
