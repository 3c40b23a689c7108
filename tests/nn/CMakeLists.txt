fibertune_add_test(NAME nn_test LABEL unit
  SOURCES tensor_file_test.cpp linalg_test.cpp cpu_allocator_test.cpp blocks_test.cpp lora_test.cpp
  LIBS fibertune_ml)
target_precompile_headers(nn_test REUSE_FROM fibertune_ml)
