# Measurements shipped as `fibertune ... bench` subcommands (one run, side by side, same threads).
add_library(fibertune_bench STATIC objective_bench.cpp video_bench.cpp)
target_include_directories(fibertune_bench PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(fibertune_bench PUBLIC fibertune_ml fibertune_data fibertune_video)
target_precompile_headers(fibertune_bench REUSE_FROM fibertune_ml)
