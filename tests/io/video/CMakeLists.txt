get_target_property(FIBERTUNE_VIDEO_HAS_FFMPEG fibertune_video FIBERTUNE_HAVE_FFMPEG)
if(FIBERTUNE_VIDEO_HAS_FFMPEG)
  fibertune_add_test(NAME video_test LABEL unit
    SOURCES round_trip_test.cpp lookup_test.cpp bad_input_test.cpp writer_test.cpp
            writer_bytes_test.cpp writer_scheduling_test.cpp synthetic_video.cpp
    LIBS fibertune_video)
else()
  message(STATUS "fibertune: video_test is off (fibertune_video was built without FFmpeg)")
endif()
