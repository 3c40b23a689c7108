fibertune_add_test(NAME cli_test LABEL unit
  SOURCES cli_test.cpp
  LIBS fibertune_ml)
target_precompile_headers(cli_test REUSE_FROM fibertune_ml)
add_dependencies(cli_test fibertune)
# `fibertune demo` end to end (needs the simulator).
if(TARGET fibertune_sim)
  fibertune_add_test(NAME demo_test LABEL unit
    SOURCES demo_test.cpp
    LIBS fibertune_base)
  add_dependencies(demo_test fibertune)
endif()
# The hostile-input corpus through the CLI under memory and time limits (torch-free harness).
fibertune_add_test(NAME hostile_corpus_test LABEL unit
  SOURCES hostile_corpus_test.cpp
  LIBS fibertune_base)
add_dependencies(hostile_corpus_test fibertune)
# The FIBERTUNE_MINIMAL configuration (docs/gpu.md) configures, and every translation unit whose
# compile command it changes compiles (-fsyntax-only; about two minutes of one core).
find_package(Python3 QUIET COMPONENTS Interpreter)
if(Python3_Interpreter_FOUND AND CMAKE_GENERATOR STREQUAL "Ninja")
  add_test(NAME minimal_configuration
           COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/check_minimal.py
                   --source ${PROJECT_SOURCE_DIR} --reference ${CMAKE_BINARY_DIR}/compile_commands.json
                   --work ${CMAKE_CURRENT_BINARY_DIR}/minimal_configuration --jobs 1
                   -- -DCMAKE_CXX_COMPILER=${CMAKE_CXX_COMPILER} -DTorch_DIR=${Torch_DIR}
                   "-DCMAKE_PREFIX_PATH=${CMAKE_PREFIX_PATH}" "-DFIBERTUNE_HEADERS_DIR=${FIBERTUNE_HEADERS_DIR}")
  set_tests_properties(minimal_configuration PROPERTIES LABELS unit)
else()
  message(STATUS "fibertune: the minimal_configuration test needs python3 and the Ninja generator; not registered")
endif()
