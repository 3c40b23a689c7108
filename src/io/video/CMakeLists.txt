# fibertune_video: reading and writing video through FFmpeg's libraries (torch-free).
# FFmpeg is optional: without it the library still builds, and opening or creating a video
# throws a fibertune::Error saying video support was not built (unavailable.cpp). Which
# sources are compiled decides this, so no source needs a FIBERTUNE_HAVE_FFMPEG #if; the
# choice is recorded on the target for the tests (property FIBERTUNE_HAVE_FFMPEG).
find_package(PkgConfig QUIET)
if(PkgConfig_FOUND AND NOT FIBERTUNE_MINIMAL)
  pkg_check_modules(FFMPEG QUIET IMPORTED_TARGET libavformat libavcodec libavutil libswscale)
endif()

if(FFMPEG_FOUND)
  message(STATUS "fibertune: FFmpeg libavcodec ${FFMPEG_libavcodec_VERSION} (video is on)")
  add_library(fibertune_video STATIC
    decoder.cpp
    ffmpeg_util.cpp
    writer.cpp
  )
  target_link_libraries(fibertune_video PRIVATE PkgConfig::FFMPEG)
else()
  fibertune_component_off("video" "FFmpeg (Debian: libavformat-dev libavcodec-dev libavutil-dev libswscale-dev)")
  add_library(fibertune_video STATIC unavailable.cpp)
endif()
target_link_libraries(fibertune_video PUBLIC fibertune_base)
set_target_properties(fibertune_video PROPERTIES FIBERTUNE_HAVE_FFMPEG "${FFMPEG_FOUND}")
