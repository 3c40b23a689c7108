# Test executables, one per area. Each executable is one ctest test by default: every process
# start loads LibTorch (~1 s), which would otherwise dominate the suite. Configure with
# -DFIBERTUNE_TEST_PER_CASE=ON to register every test case on its own (gtest_discover_tests);
# otherwise pick cases with the executable's --gtest_filter.
# Labels: `unit` (the default suite, fast), `slow` (opt-in: ctest -L slow), `gpu` (GPU hosts).
include(GoogleTest)
option(FIBERTUNE_TEST_PER_CASE "Register each GoogleTest case as its own ctest test" OFF)
set(FIBERTUNE_TEST_DATA "${CMAKE_CURRENT_SOURCE_DIR}/fixtures")
set(FIBERTUNE_TESTS_DIR "${CMAKE_CURRENT_SOURCE_DIR}")  # for "support/..." includes

# fibertune_add_test(NAME <exe> LABEL <label> SOURCES <files...> [LIBS <libs...>])
function(fibertune_add_test)
  cmake_parse_arguments(T "" "NAME;LABEL" "SOURCES;LIBS" ${ARGN})
  add_executable(${T_NAME} ${T_SOURCES})
  target_link_libraries(${T_NAME} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main)
  target_include_directories(${T_NAME} PRIVATE ${FIBERTUNE_TESTS_DIR})
  target_compile_definitions(${T_NAME} PRIVATE
    FIBERTUNE_TEST_DATA_DIR="${FIBERTUNE_TEST_DATA}"
    FIBERTUNE_CLI_PATH="$<TARGET_FILE:fibertune>")
  # The idle-wait policies the CLI adopts (nn/runtime.h adopt_idle_wait_policies), for the tests
  # that run the library in their own process. Per-case registration leaves the libraries'
  # defaults: gtest_discover_tests' PROPERTIES cannot carry a list value.
  set(wait_policies "OMP_WAIT_POLICY=PASSIVE;OPENBLAS_THREAD_TIMEOUT=4")
  if(FIBERTUNE_TEST_PER_CASE)
    gtest_discover_tests(${T_NAME} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS ${T_LABEL})
  else()
    add_test(NAME ${T_NAME} COMMAND ${T_NAME})
    set_tests_properties(${T_NAME} PROPERTIES LABELS ${T_LABEL} ENVIRONMENT "${wait_policies}")
  endif()
endfunction()

# libzip writes the tests' .npz archives (tests/support/npz_writer.h), independently of the reader.
# (pkg-config: Debian's libzip CMake config also wants the zipcmp tools of another package.)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBZIP QUIET IMPORTED_TARGET libzip)
if(NOT TARGET PkgConfig::LIBZIP)
  message(FATAL_ERROR "fibertune: the tests need libzip (Debian: libzip-dev; scripts/setup.sh installs it), "
                      "or configure with -DFIBERTUNE_BUILD_TESTS=OFF")
endif()

add_subdirectory(core)
add_subdirectory(io)
add_subdirectory(nn)
add_subdirectory(objective)
add_subdirectory(diagnostics)
add_subdirectory(data)
add_subdirectory(models)
add_subdirectory(sim)
add_subdirectory(train)
add_subdirectory(eval)
add_subdirectory(serve)
add_subdirectory(pretrain)
add_subdirectory(report)
add_subdirectory(tools)
