# fibertune_pretrain: building the embedded benchmark's pretrained assets (the tiny teacher
# trained on labelled renders of the simulator). Needs the simulator.
if(NOT TARGET fibertune_sim)
  return()
endif()
add_library(fibertune_pretrain STATIC
  scene_set.cpp
  teacher_pretrain.cpp
)
target_link_libraries(fibertune_pretrain PUBLIC fibertune_sim fibertune_models fibertune_data fibertune_ml)
target_precompile_headers(fibertune_pretrain REUSE_FROM fibertune_ml)
