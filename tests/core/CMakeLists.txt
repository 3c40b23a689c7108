fibertune_add_test(NAME core_test LABEL unit
  SOURCES atomic_file_test.cpp config_test.cpp json_file_test.cpp limits_test.cpp safe_path_test.cpp
  LIBS fibertune_base)
