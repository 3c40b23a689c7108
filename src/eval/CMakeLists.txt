# fibertune_eval: evaluation runners and metrics (Wilson intervals, the stage-count runner
# over the Env / Policy seams, a trained checkpoint as a Policy). The scripted-expert policy
# needs the simulator and is compiled only when fibertune_sim exists (property
# FIBERTUNE_HAVE_SIM records which).
add_library(fibertune_eval STATIC
  compare.cpp
  features.cpp
  model_policy.cpp
  runner.cpp
  temporal_ensemble.cpp
  wilson.cpp
)
target_link_libraries(fibertune_eval PUBLIC fibertune_ml fibertune_video fibertune_train)
target_precompile_headers(fibertune_eval REUSE_FROM fibertune_ml)
if(TARGET fibertune_sim)
  target_sources(fibertune_eval PRIVATE expert_policy.cpp)
  target_link_libraries(fibertune_eval PUBLIC fibertune_sim)
  set_target_properties(fibertune_eval PROPERTIES FIBERTUNE_HAVE_SIM ON)
else()
  set_target_properties(fibertune_eval PROPERTIES FIBERTUNE_HAVE_SIM OFF)
endif()
