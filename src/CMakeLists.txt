# Two libraries: fibertune_base (core + io) never includes LibTorch, so its translation units
# compile in seconds; fibertune_ml (nn, objective, diagnostics) shares one precompiled
# <torch/torch.h>.

add_library(fibertune_base STATIC
  core/assets.cpp
  core/atomic_file.cpp
  core/config.cpp
  core/config_text.cpp
  core/json.cpp
  core/json_file.cpp
  core/limits.cpp
  core/log.cpp
  core/mapped_file.cpp
  core/rng.cpp
  core/safe_path.cpp
  core/toml_ascii.cpp
  io/png.cpp
  io/safetensors.cpp
)
target_include_directories(fibertune_base PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(fibertune_base PUBLIC fibertune_headers Threads::Threads PRIVATE ZLIB::ZLIB)
target_include_directories(fibertune_base SYSTEM PRIVATE ${TOMLPLUSPLUS_INCLUDE})
# The source tree's assets/, the fallback when FIBERTUNE_ASSETS is unset (core/assets.h).
set_source_files_properties(core/assets.cpp PROPERTIES
  COMPILE_DEFINITIONS "FIBERTUNE_SOURCE_ASSETS_DIR=\"${PROJECT_SOURCE_DIR}/assets\"")

# File formats with optional system libraries (codecs, FFmpeg): one torch-free library each,
# switched off with a one-line message when their packages are absent.
add_subdirectory(io/parquet)
add_subdirectory(io/numpy)
add_subdirectory(io/video)

add_library(fibertune_ml STATIC
  nn/attention.cpp
  nn/cpu_allocator.cpp
  nn/device.cpp
  nn/linalg.cpp
  nn/lora.cpp
  nn/mlp.cpp
  nn/recompute.cpp
  nn/rms_norm.cpp
  nn/rope.cpp
  nn/runtime.cpp
  nn/tensor_file.cpp
  objective/action_probe.cpp
  objective/adapter.cpp
  objective/alignment.cpp
  objective/literal.cpp
  objective/objective.cpp
  objective/pressure.cpp
  objective/ridge_filter.cpp
  objective/schedule.cpp
  objective/spectral_entropy.cpp
  objective/token_pairing.cpp
  objective/variant.cpp
  diagnostics/cross_fit.cpp
  diagnostics/similarity.cpp
)
target_link_libraries(fibertune_ml PUBLIC fibertune_base ${TORCH_LIBRARIES})
target_precompile_headers(fibertune_ml PRIVATE <torch/torch.h>)
# Definitions go on the few files that use them, so the other targets can reuse this
# target's precompiled header unchanged.
set_source_files_properties(nn/runtime.cpp PROPERTIES
  COMPILE_DEFINITIONS "FIBERTUNE_GIT_REVISION=\"${FIBERTUNE_GIT_REVISION}\"")
if(FIBERTUNE_HAVE_OPENBLAS)
  set_property(SOURCE nn/linalg.cpp nn/runtime.cpp APPEND PROPERTY COMPILE_DEFINITIONS FIBERTUNE_HAVE_OPENBLAS=1)
  target_include_directories(fibertune_ml SYSTEM PRIVATE ${CBLAS_INCLUDE})
  target_link_libraries(fibertune_ml PRIVATE ${OPENBLAS_LIBRARY})
endif()
# Peak GPU memory (nn/device.cpp) from the CUDA caching allocator, where this LibTorch has CUDA
# and its allocator header offers getDeviceStats / resetPeakStats (their namespace has moved
# between releases, so a test program decides).
if(TARGET torch_cuda)
  fibertune_links_with_torch(FIBERTUNE_CUDA_MEMORY_STATS SOURCE [[
    #include <c10/cuda/CUDACachingAllocator.h>
    int main() {
      c10::cuda::CUDACachingAllocator::resetPeakStats(0);
      return c10::cuda::CUDACachingAllocator::getDeviceStats(0).allocated_bytes[0].peak > 0;
    }
  ]])
  if(FIBERTUNE_CUDA_MEMORY_STATS)
    set_property(SOURCE nn/device.cpp APPEND PROPERTY COMPILE_DEFINITIONS FIBERTUNE_HAVE_CUDA_MEMORY_STATS=1)
    message(STATUS "fibertune: CUDA caching allocator statistics on (peak GPU memory in benches)")
  else()
    message(STATUS "fibertune: this LibTorch's CUDA allocator statistics do not compile; peak GPU memory is not reported")
  endif()
endif()

add_subdirectory(io/hdf5)
add_subdirectory(models)
add_subdirectory(data)
add_subdirectory(sim)
add_subdirectory(train)
add_subdirectory(eval)
add_subdirectory(serve)
add_subdirectory(pretrain)
add_subdirectory(report)
