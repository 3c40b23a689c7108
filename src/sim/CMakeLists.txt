# fibertune_sim: the embedded MuJoCo pick-place benchmark (scene, offscreen renderer, stage
# detection, scripted expert, recorder). Optional: without MuJoCo or the GL headers the target
# does not exist, and `fibertune sim ...` / `fibertune eval --env pickplace` say the benchmark
# was not built. The GL platform libraries (libOSMesa, libEGL) are opened at run time
# (gl_context.h explains why), so only their headers are needed here.
# Found by header and library rather than Debian's mujocoConfig.cmake, whose imported target
# lists include folders the package does not ship (/usr/include/libqhull_r), which fails CMake's
# generate step.
if(FIBERTUNE_MINIMAL)
  fibertune_component_off("the pick-place benchmark" "")
  return()
endif()
find_path(FIBERTUNE_MUJOCO_INCLUDE mujoco/mujoco.h)
find_library(FIBERTUNE_MUJOCO_LIBRARY mujoco)
find_path(FIBERTUNE_OSMESA_INCLUDE GL/osmesa.h)
find_path(FIBERTUNE_EGL_INCLUDE EGL/egl.h)

if(NOT FIBERTUNE_MUJOCO_INCLUDE OR NOT FIBERTUNE_MUJOCO_LIBRARY)
  fibertune_component_off("the pick-place benchmark" "MuJoCo (Debian: libmujoco-dev)")
  return()
endif()
if(NOT FIBERTUNE_OSMESA_INCLUDE OR NOT FIBERTUNE_EGL_INCLUDE)
  fibertune_component_off("the pick-place benchmark" "GL/osmesa.h or EGL/egl.h (Debian: libosmesa6-dev libegl-dev)")
  return()
endif()
file(STRINGS "${FIBERTUNE_MUJOCO_INCLUDE}/mujoco/mujoco.h" _mj_version REGEX "define mjVERSION_HEADER")
string(REGEX MATCH "[0-9]+" _mj_version "${_mj_version}")
message(STATUS "fibertune: MuJoCo (header version ${_mj_version}) ${FIBERTUNE_MUJOCO_LIBRARY}; the pick-place benchmark is on")

add_library(fibertune_sim STATIC
  expert.cpp
  gl_context.cpp
  kinematics.cpp
  mujoco_errors.cpp
  pickplace_env.cpp
  renderer.cpp
  scene.cpp
  stages.cpp
)
target_include_directories(fibertune_sim SYSTEM PUBLIC ${FIBERTUNE_MUJOCO_INCLUDE}
                           PRIVATE ${FIBERTUNE_OSMESA_INCLUDE} ${FIBERTUNE_EGL_INCLUDE})
target_link_libraries(fibertune_sim PUBLIC fibertune_base ${FIBERTUNE_MUJOCO_LIBRARY} PRIVATE ${CMAKE_DL_LIBS})

# The recorder writes LeRobot datasets, so it needs LibTorch and the data layer; it is a
# target of its own to keep the simulator core free of LibTorch.
add_library(fibertune_sim_record STATIC recorder.cpp)
target_link_libraries(fibertune_sim_record PUBLIC fibertune_sim fibertune_data)
target_precompile_headers(fibertune_sim_record REUSE_FROM fibertune_ml)
