# Tests of src/pretrain (needs the simulator).
if(NOT TARGET fibertune_pretrain)
  return()
endif()
fibertune_add_test(NAME pretrain_test LABEL unit
  SOURCES teacher_pretrain_test.cpp
  LIBS fibertune_pretrain)
target_precompile_headers(pretrain_test REUSE_FROM fibertune_ml)
