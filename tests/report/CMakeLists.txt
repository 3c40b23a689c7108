# Tests of src/report (torch-free).
fibertune_add_test(NAME report_test LABEL unit
  SOURCES report_test.cpp
  LIBS fibertune_report)
# The HTML as headless Chromium draws it (skipped when Chromium is absent), screenshots read with
# io/png.h.
fibertune_add_test(NAME report_render_test LABEL unit
  SOURCES render_test.cpp
  LIBS fibertune_report)
