# libFuzzer harness for the safetensors header parser. The main build may use g++, which has no
# libFuzzer, so the harness is built by invoking clang++ directly on the sources it needs.
find_program(FIBERTUNE_CLANGXX NAMES clang++ clang++-14)
if(NOT FIBERTUNE_CLANGXX)
  message(STATUS "fibertune: clang++ not found; the safetensors fuzzer is not built")
  return()
endif()

set(fuzz_flags -std=c++20 -g -O1 -fno-omit-frame-pointer
               -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all ${FIBERTUNE_FMT_FLAGS})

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
# config.cpp compiles toml++ (~15 s of clang per harness) and only config_fuzz needs it;
# assets.cpp needs the source tree's path (set in src/CMakeLists.txt) and no harness uses it.
list(FILTER core_sources EXCLUDE REGEX "/core/(config|assets)\\.cpp$")
file(GLOB core_headers CONFIGURE_DEPENDS ${src_dir}/core/*.h)

# Every harness links the core sources: compile them once, as objects with the harnesses'
# flags, rather than in each harness's clang++ call (~25 s of clang apiece, seven times).
set(core_objects)
file(MAKE_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/core_objects)
foreach(source ${core_sources})
  get_filename_component(stem ${source} NAME_WE)
  set(object ${CMAKE_CURRENT_BINARY_DIR}/core_objects/${stem}.o)
  add_custom_command(
    OUTPUT ${object}
    COMMAND ${FIBERTUNE_CLANGXX} ${fuzz_flags} -I${src_dir} -idirafter ${NLOHMANN_JSON_INCLUDE} -c ${source}
            -o ${object}
    DEPENDS ${source} ${core_headers}
    COMMENT "Compiling core/${stem}.cpp for the fuzzers with clang++"
    VERBATIM)
  list(APPEND core_objects ${object})
endforeach()
# One target owns the objects (generators other than Ninja must not run a rule per harness).
add_custom_target(fuzz_core_objects DEPENDS ${core_objects})

# fibertune_add_fuzzer(NAME <name> SOURCES <harness + library sources> [DEFINES <-D...>]
#                      [LIBS <-l...>] [DICT <file>] [SEEDS <read-only seed dirs...>])
# builds <name> with clang++ and registers the `slow` test <name>_bounded: a minute of fuzzing
# that passes when no input crashes. New inputs accumulate in <build>/<name>_corpus (the first,
# writable corpus directory); a crashing input is saved as <name>-crash-* in this build folder.
function(fibertune_add_fuzzer)
  cmake_parse_arguments(F "" "NAME;DICT" "SOURCES;DEFINES;LIBS;SEEDS" ${ARGN})
  set(fuzzer ${CMAKE_CURRENT_BINARY_DIR}/${F_NAME})
  file(GLOB_RECURSE headers CONFIGURE_DEPENDS ${src_dir}/*.h)
  # -idirafter, not -isystem: an -isystem /usr/include would break libstdc++'s #include_next.
  add_custom_command(
    OUTPUT ${fuzzer}
    COMMAND ${FIBERTUNE_CLANGXX} ${fuzz_flags} -I${src_dir} -idirafter ${NLOHMANN_JSON_INCLUDE}
            ${F_DEFINES} ${F_SOURCES} ${core_objects} ${F_LIBS} ${FIBERTUNE_FMT_LINK} -o ${fuzzer}
    DEPENDS ${F_SOURCES} ${core_objects} ${headers}
    COMMENT "Building the ${F_NAME} fuzzer with clang++"
    VERBATIM)
  add_custom_target(${F_NAME}_harness ALL DEPENDS ${fuzzer})
  add_dependencies(${F_NAME}_harness fuzz_core_objects)
  set(corpus ${CMAKE_CURRENT_BINARY_DIR}/${F_NAME}_corpus)
  file(MAKE_DIRECTORY ${corpus})
  set(dict_arg)
  if(F_DICT)
    set(dict_arg -dict=${F_DICT})
  endif()
  add_test(NAME ${F_NAME}_bounded
           COMMAND ${fuzzer} -max_total_time=60 -rss_limit_mb=2048 -timeout=10 ${dict_arg}
                   -artifact_prefix=${CMAKE_CURRENT_BINARY_DIR}/${F_NAME}-
                   -print_final_stats=1 ${corpus} ${F_SEEDS})
  set_tests_properties(${F_NAME}_bounded PROPERTIES LABELS slow TIMEOUT 180)
endfunction()

# safetensors: seeds are valid files made by our own writer, generated when the tests run.
fibertune_add_fuzzer(NAME safetensors_fuzz
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/safetensors_fuzz.cpp ${src_dir}/io/safetensors.cpp
  DICT ${CMAKE_CURRENT_SOURCE_DIR}/safetensors.dict
  SEEDS ${CMAKE_CURRENT_BINARY_DIR}/safetensors_seeds)
add_executable(safetensors_fuzz_seeds safetensors_fuzz_seeds.cpp)
target_link_libraries(safetensors_fuzz_seeds PRIVATE fibertune_base)
add_test(NAME safetensors_fuzz_seeds
         COMMAND safetensors_fuzz_seeds ${CMAKE_CURRENT_BINARY_DIR}/safetensors_seeds)
set_tests_properties(safetensors_fuzz_seeds PROPERTIES FIXTURES_SETUP safetensors_seeds LABELS slow)
set_tests_properties(safetensors_fuzz_bounded PROPERTIES FIXTURES_REQUIRED safetensors_seeds)

# npy headers, the restricted unpickler and the zip reader; seeds are the NumPy-written fixtures.
file(GLOB numpy_sources CONFIGURE_DEPENDS ${src_dir}/io/numpy/*.cpp)
fibertune_add_fuzzer(NAME npy_fuzz
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/npy_fuzz.cpp ${numpy_sources}
  LIBS -lz
  SEEDS ${CMAKE_CURRENT_SOURCE_DIR}/../tests/fixtures/numpy)

# The parquet reader (footer, thrift, pages, levels, codecs); seeds are the fixtures written by
# independent implementations. Codecs follow what src/io/parquet found.
file(GLOB parquet_sources CONFIGURE_DEPENDS ${src_dir}/io/parquet/*.cpp)
set(parquet_defines)
set(parquet_libs -lz)
foreach(codec SNAPPY ZSTD)
  if(${codec}_INCLUDE AND ${codec}_LIBRARY)
    list(APPEND parquet_defines -DFIBERTUNE_HAVE_${codec}=1)
    list(APPEND parquet_libs ${${codec}_LIBRARY})
  endif()
endforeach()
# Only the .parquet files: the fixture folder may also hold the npm packages that made them.
file(GLOB parquet_seeds ${CMAKE_CURRENT_SOURCE_DIR}/../tests/fixtures/parquet/*.parquet)
file(COPY ${parquet_seeds} DESTINATION ${CMAKE_CURRENT_BINARY_DIR}/parquet_seeds)
fibertune_add_fuzzer(NAME parquet_fuzz
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/parquet_fuzz.cpp ${parquet_sources}
  DEFINES ${parquet_defines}
  LIBS ${parquet_libs}
  SEEDS ${CMAKE_CURRENT_BINARY_DIR}/parquet_seeds)

# The run configuration: TOML documents and key=value overrides (toml++ underneath); seeds are
# small documents and override lists. Each input must load or fail with fibertune::Error, and
# whatever loads must survive to_toml() and back unchanged.
fibertune_add_fuzzer(NAME config_fuzz
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/config_fuzz.cpp ${src_dir}/core/config.cpp
  DEFINES -idirafter ${TOMLPLUSPLUS_INCLUDE}
  SEEDS ${CMAKE_CURRENT_SOURCE_DIR}/config_seeds)

# A LeRobot dataset's meta files (info.json, .jsonl tables) and the path templates they name,
# and the path-template formatter on its own; seeds are the fixture's info.json and variants.
fibertune_add_fuzzer(NAME lerobot_meta_fuzz
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/lerobot_meta_fuzz.cpp ${src_dir}/data/lerobot/info.cpp
  SEEDS ${CMAKE_CURRENT_SOURCE_DIR}/lerobot_meta_seeds)
fibertune_add_fuzzer(NAME path_template_fuzz
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/path_template_fuzz.cpp ${src_dir}/data/lerobot/info.cpp
  SEEDS ${CMAKE_CURRENT_SOURCE_DIR}/path_template_seeds)

# A checkpoint's JSON files (training_step.json, fibertune_processor.json, config.json) through
# their torch-free readers; seeds are the shipped base policy's files and a run's progress.
fibertune_add_fuzzer(NAME checkpoint_json_fuzz
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/checkpoint_json_fuzz.cpp ${src_dir}/train/training_progress.cpp
          ${src_dir}/train/processor_settings.cpp ${src_dir}/data/loader_state.cpp ${src_dir}/data/norm_mode.cpp
          ${src_dir}/data/delta_dims.cpp ${src_dir}/models/configs.cpp
  SEEDS ${CMAKE_CURRENT_SOURCE_DIR}/checkpoint_json_seeds)
