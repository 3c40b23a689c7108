# libFuzzer harness for the safetensors header parser. The main build may use g++, which has no
# libFuzzer, so the harness is built by invoking clang++ directly on the sources it needs.
find_program(FIBERTUNE_CLANGXX NAMES clang++ clang++-14)
if(NOT FIBERTUNE_CLANGXX)
  message(STATUS "fibertune: clang++ not found; the safetensors fuzzer is not built")
  return()
endif()

set(fuzz_flags -std=c++20 -g -O1 -fno-omit-frame-pointer
               -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all)

# clang++ without compiler-rt (Debian: libclang-rt-14-dev) cannot link -fsanitize=fuzzer.
set(probe_source ${CMAKE_CURRENT_BINARY_DIR}/probe.cpp)
file(WRITE ${probe_source}
     "#include <cstddef>\n#include <cstdint>\n"
     "extern \"C\" int LLVMFuzzerTestOneInput(const uint8_t*, size_t) { return 0; }\n")
execute_process(
  COMMAND ${FIBERTUNE_CLANGXX} ${fuzz_flags} ${probe_source} -o ${CMAKE_CURRENT_BINARY_DIR}/probe
  RESULT_VARIABLE probe_result OUTPUT_QUIET ERROR_QUIET)
if(NOT probe_result EQUAL 0)
  message(STATUS "fibertune: ${FIBERTUNE_CLANGXX} cannot link -fsanitize=fuzzer "
                 "(Debian: libclang-rt-14-dev); the safetensors fuzzer is not built")
  return()
endif()
message(STATUS "fibertune: safetensors fuzzer built with ${FIBERTUNE_CLANGXX}")

set(src_dir ${CMAKE_CURRENT_SOURCE_DIR}/../src)
file(GLOB core_sources CONFIGURE_DEPENDS ${src_dir}/core/*.cpp)
file(GLOB core_headers CONFIGURE_DEPENDS ${src_dir}/core/*.h)
set(fuzz_sources ${CMAKE_CURRENT_SOURCE_DIR}/safetensors_fuzz.cpp ${src_dir}/io/safetensors.cpp
                 ${core_sources})
set(fuzzer ${CMAKE_CURRENT_BINARY_DIR}/safetensors_fuzz)
# -idirafter, not -isystem: an -isystem /usr/include would break libstdc++'s #include_next.
add_custom_command(
  OUTPUT ${fuzzer}
  COMMAND ${FIBERTUNE_CLANGXX} ${fuzz_flags} -I${src_dir} -idirafter ${NLOHMANN_JSON_INCLUDE}
          ${fuzz_sources} -o ${fuzzer}
  DEPENDS ${fuzz_sources} ${core_headers} ${src_dir}/io/safetensors.h
  COMMENT "Building the safetensors fuzzer with clang++"
  VERBATIM)
add_custom_target(safetensors_fuzz_harness ALL DEPENDS ${fuzzer})

# Seeds are valid files made by our own writer, generated when the tests run.
add_executable(safetensors_fuzz_seeds safetensors_fuzz_seeds.cpp)
target_link_libraries(safetensors_fuzz_seeds PRIVATE fibertune_base)

set(corpus ${CMAKE_CURRENT_BINARY_DIR}/corpus)
add_test(NAME safetensors_fuzz_seeds COMMAND safetensors_fuzz_seeds ${corpus})
set_tests_properties(safetensors_fuzz_seeds PROPERTIES FIXTURES_SETUP fuzz_corpus LABELS slow)
# Passes when a minute of fuzzing finds no crash; new inputs accumulate in the corpus and any
# crashing input is saved as crash-* in this build directory.
add_test(NAME safetensors_fuzz_bounded
         COMMAND ${fuzzer} -max_total_time=60 -rss_limit_mb=2048 -timeout=10
                 -dict=${CMAKE_CURRENT_SOURCE_DIR}/safetensors.dict
                 -artifact_prefix=${CMAKE_CURRENT_BINARY_DIR}/ -print_final_stats=1 ${corpus})
set_tests_properties(safetensors_fuzz_bounded PROPERTIES FIXTURES_REQUIRED fuzz_corpus
                     LABELS slow TIMEOUT 180)
