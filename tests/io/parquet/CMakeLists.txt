fibertune_add_test(NAME parquet_test LABEL unit
  SOURCES fixture_test.cpp round_trip_test.cpp bad_input_test.cpp budget_test.cpp node_cross_check_test.cpp
  LIBS fibertune_parquet)
