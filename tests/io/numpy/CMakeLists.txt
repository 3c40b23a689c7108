fibertune_add_test(NAME numpy_test LABEL unit
  SOURCES npy_test.cpp npz_test.cpp pickle_test.cpp
  LIBS fibertune_numpy PkgConfig::LIBZIP)
