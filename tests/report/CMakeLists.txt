# Tests of src/report (torch-free).
fibertune_add_test(NAME report_test LABEL unit
  SOURCES report_test.cpp
  LIBS fibertune_report)
