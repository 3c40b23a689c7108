# Which c10d collective backends src/train/distributed.cpp can use. Each is compiled in only when
# this LibTorch has it, and says in one line when it does not; a world of one process needs none.
#   Gloo (CPU): the Gloo headers (Debian: libgloo-dev; a PyTorch install may ship them under its
#     include/, or point GLOO_INCLUDE_DIR at a copy) and a LibTorch built with USE_GLOO.
#   NCCL (CUDA): only in CUDA builds of LibTorch (PyTorch 2.x's own). ProcessGroupNCCL.hpp
#     compiles only under USE_C10D_NCCL, which such a build exports as a compile definition of
#     its torch_cuda target (as torch_cpu exports USE_C10D_GLOO); it also needs nccl.h (pip: the
#     nvidia-nccl-cu* package next to torch, or NCCL_ROOT). A test program that links
#     ProcessGroupNCCL confirms it. Not testable on a machine without CUDA.
set(FIBERTUNE_HAVE_GLOO OFF)
find_path(GLOO_INCLUDE_DIR gloo/config.h HINTS ${TORCH_INSTALL_PREFIX}/include)
if(GLOO_INCLUDE_DIR)
  fibertune_links_with_torch(FIBERTUNE_C10D_GLOO_LINKS INCLUDE ${GLOO_INCLUDE_DIR} DEFINE USE_C10D_GLOO SOURCE [[
    #include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
    int main() { return c10d::ProcessGroupGloo::createDefaultDevice() ? 0 : 1; }
  ]])
  if(FIBERTUNE_C10D_GLOO_LINKS)
    set(FIBERTUNE_HAVE_GLOO ON)
    message(STATUS "fibertune: c10d Gloo backend on (${GLOO_INCLUDE_DIR}/gloo)")
  else()
    message(STATUS "fibertune: this LibTorch has no c10d Gloo backend; multi-process CPU training is off")
  endif()
else()
  message(STATUS "fibertune: Gloo headers not found (Debian: libgloo-dev); multi-process CPU training is off")
endif()

set(FIBERTUNE_HAVE_NCCL OFF)
set(_torch_cuda_definitions "")
if(TARGET torch_cuda)
  get_target_property(_torch_cuda_definitions torch_cuda INTERFACE_COMPILE_DEFINITIONS)
endif()
if(NOT TARGET torch_cuda)
  message(STATUS "fibertune: LibTorch without CUDA; the c10d NCCL backend is off")
elseif(NOT "USE_C10D_NCCL" IN_LIST _torch_cuda_definitions)
  message(STATUS "fibertune: this CUDA LibTorch was built without c10d NCCL; the NCCL backend is off")
else()
  find_path(NCCL_INCLUDE_DIR nccl.h
            HINTS ${NCCL_ROOT}/include $ENV{NCCL_ROOT}/include $ENV{NCCL_HOME}/include
                  ${TORCH_INSTALL_PREFIX}/../nvidia/nccl/include ${CUDAToolkit_INCLUDE_DIRS})
  if(NCCL_INCLUDE_DIR)
    fibertune_links_with_torch(FIBERTUNE_C10D_NCCL_LINKS INCLUDE ${NCCL_INCLUDE_DIR} DEFINE USE_C10D_NCCL SOURCE [[
      #include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
      int main() {
        auto options = c10d::ProcessGroupNCCL::Options::create();
        return options->timeout.count() > 0 ? 0 : 1;
      }
      void join(const c10::intrusive_ptr<c10d::Store>& store) {
        c10::make_intrusive<c10d::ProcessGroupNCCL>(store, 0, 1, c10d::ProcessGroupNCCL::Options::create());
      }
    ]])
    if(FIBERTUNE_C10D_NCCL_LINKS)
      set(FIBERTUNE_HAVE_NCCL ON)
      message(STATUS "fibertune: c10d NCCL backend on (${NCCL_INCLUDE_DIR}/nccl.h)")
    else()
      message(STATUS "fibertune: this CUDA LibTorch has no usable c10d NCCL backend; multi-GPU training is off")
    endif()
  else()
    message(STATUS "fibertune: nccl.h not found (pip: nvidia-nccl-cu12, or set NCCL_ROOT); the NCCL backend is off")
  endif()
endif()

# Only distributed.cpp sees the backend headers and definitions, so the target keeps reusing the
# shared precompiled header.
set(_c10d_definitions "")
set(_c10d_includes "")
# (A system folder such as /usr/include must not be repeated: -isystem /usr/include would break
# the C++ headers' #include_next.)
if(FIBERTUNE_HAVE_GLOO)
  list(APPEND _c10d_definitions USE_C10D_GLOO FIBERTUNE_HAVE_GLOO=1)
  if(NOT GLOO_INCLUDE_DIR IN_LIST CMAKE_CXX_IMPLICIT_INCLUDE_DIRECTORIES)
    list(APPEND _c10d_includes ${GLOO_INCLUDE_DIR})
  endif()
endif()
if(FIBERTUNE_HAVE_NCCL)
  list(APPEND _c10d_definitions USE_C10D_NCCL FIBERTUNE_HAVE_NCCL=1)
  if(NOT NCCL_INCLUDE_DIR IN_LIST CMAKE_CXX_IMPLICIT_INCLUDE_DIRECTORIES)
    list(APPEND _c10d_includes ${NCCL_INCLUDE_DIR})
  endif()
endif()
set_source_files_properties(distributed.cpp PROPERTIES
  COMPILE_DEFINITIONS "${_c10d_definitions}" INCLUDE_DIRECTORIES "${_c10d_includes}")
