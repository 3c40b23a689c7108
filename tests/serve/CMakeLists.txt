# Tests of src/serve: the protocol, the server and the batcher with test policies (torch-free),
# and `fibertune serve` / `eval --server` end to end on the shipped base policy.
if(NOT TARGET fibertune_serve)
  return()
endif()
fibertune_add_test(NAME serve_test LABEL unit
  SOURCES serve_test.cpp
  LIBS fibertune_serve_protocol)
if(TARGET fibertune_sim)
  fibertune_add_test(NAME serve_cli_test LABEL unit
    SOURCES serve_cli_test.cpp
    LIBS fibertune_serve_protocol)
  add_dependencies(serve_cli_test fibertune)
endif()
