# linalg_test.cpp is added by the objective work
fibertune_add_test(NAME nn_test LABEL unit
  SOURCES tensor_file_test.cpp
  LIBS fibertune_ml)
