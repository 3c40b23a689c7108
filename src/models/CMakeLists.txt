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
  weights.cpp
  tokenizer.cpp
)
target_link_libraries(fibertune_models PUBLIC fibertune_ml)
target_precompile_headers(fibertune_models REUSE_FROM fibertune_ml)

# SentencePiece (the pi0.5 tokenizer), optional: without it Tokenizer::load fails with one line.
# The library is dlopen()ed at run time, not linked (tokenizer.cpp says why: its bundled
# protobuf clashes with LibTorch's); the header fixes the interface.
find_package(PkgConfig QUIET)
if(PkgConfig_FOUND)
  pkg_check_modules(PC_SENTENCEPIECE QUIET sentencepiece)
endif()
find_path(SENTENCEPIECE_INCLUDE sentencepiece_processor.h HINTS ${PC_SENTENCEPIECE_INCLUDE_DIRS})
find_library(SENTENCEPIECE_LIBRARY sentencepiece HINTS ${PC_SENTENCEPIECE_LIBRARY_DIRS})
if(SENTENCEPIECE_INCLUDE AND SENTENCEPIECE_LIBRARY)
  message(STATUS "fibertune: SentencePiece ${SENTENCEPIECE_LIBRARY} (tokenizer is on)")
  set_property(SOURCE tokenizer.cpp APPEND PROPERTY COMPILE_DEFINITIONS FIBERTUNE_HAVE_SENTENCEPIECE=1
               "FIBERTUNE_SENTENCEPIECE_LIBRARY=\"${SENTENCEPIECE_LIBRARY}\"")
  target_include_directories(fibertune_models SYSTEM PRIVATE ${SENTENCEPIECE_INCLUDE})
  target_link_libraries(fibertune_models PRIVATE ${CMAKE_DL_LIBS})
else()
  message(STATUS "fibertune: SentencePiece not found (Debian: libsentencepiece-dev); the tokenizer is off")
endif()
