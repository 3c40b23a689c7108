# fibertune_models: the policies (pi0.5, OpenVLA-OFT) and the RADIO teacher.
add_library(fibertune_models STATIC
  configs.cpp
  gemma.cpp
  pi05.cpp
  pi05_policy.cpp
  pi05_prompt.cpp
  policy.cpp
  radio.cpp
  radio_teacher.cpp
  siglip.cpp
  pi05_weights.cpp
  tokenizer.cpp
)
target_link_libraries(fibertune_models PUBLIC fibertune_ml)
target_precompile_headers(fibertune_models REUSE_FROM fibertune_ml)
# Torch-free (the checkpoint fuzzer compiles it without LibTorch): no precompiled torch header.
set_source_files_properties(configs.cpp PROPERTIES SKIP_PRECOMPILE_HEADERS ON)

# SentencePiece (the pi0.5 tokenizer), optional: without it Tokenizer::load fails with one line.
# The library is dlopen()ed at run time, not linked (tokenizer.cpp says why: its bundled
# protobuf clashes with LibTorch's); the header fixes the interface. So a copy of Debian's
# header and libsentencepiece.so.0 (which needs only the C++ runtime) serves a host without the
# package: FIBERTUNE_SENTENCEPIECE_ROOT, the only place a FIBERTUNE_MINIMAL build looks.
set(FIBERTUNE_SENTENCEPIECE_ROOT "" CACHE PATH
    "Folder with include/sentencepiece_processor.h and lib/libsentencepiece.so (a copy of Debian's)")
if(FIBERTUNE_MINIMAL)
  if(FIBERTUNE_SENTENCEPIECE_ROOT)
    find_path(SENTENCEPIECE_INCLUDE sentencepiece_processor.h HINTS ${FIBERTUNE_SENTENCEPIECE_ROOT}/include NO_DEFAULT_PATH)
    find_library(SENTENCEPIECE_LIBRARY sentencepiece HINTS ${FIBERTUNE_SENTENCEPIECE_ROOT}/lib NO_DEFAULT_PATH)
  endif()
else()
  find_package(PkgConfig QUIET)
  if(PkgConfig_FOUND)
    pkg_check_modules(PC_SENTENCEPIECE QUIET sentencepiece)
  endif()
  find_path(SENTENCEPIECE_INCLUDE sentencepiece_processor.h
            HINTS ${FIBERTUNE_SENTENCEPIECE_ROOT}/include ${PC_SENTENCEPIECE_INCLUDE_DIRS})
  find_library(SENTENCEPIECE_LIBRARY sentencepiece
               HINTS ${FIBERTUNE_SENTENCEPIECE_ROOT}/lib ${PC_SENTENCEPIECE_LIBRARY_DIRS})
endif()
if(SENTENCEPIECE_INCLUDE AND SENTENCEPIECE_LIBRARY)
  message(STATUS "fibertune: SentencePiece ${SENTENCEPIECE_LIBRARY} (tokenizer is on)")
  set_property(SOURCE tokenizer.cpp APPEND PROPERTY COMPILE_DEFINITIONS FIBERTUNE_HAVE_SENTENCEPIECE=1
               "FIBERTUNE_SENTENCEPIECE_LIBRARY=\"${SENTENCEPIECE_LIBRARY}\"")
  target_include_directories(fibertune_models SYSTEM PRIVATE ${SENTENCEPIECE_INCLUDE})
  target_link_libraries(fibertune_models PRIVATE ${CMAKE_DL_LIBS})
else()
  fibertune_component_off("the tokenizer" "SentencePiece (Debian: libsentencepiece-dev, or FIBERTUNE_SENTENCEPIECE_ROOT)")
endif()
