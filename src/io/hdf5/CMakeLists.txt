# fibertune_hdf5: reading HDF5 files (LIBERO demos) through libhdf5's C API, torch-free.
# libhdf5 is optional: without it the library still builds and opening a file throws a
# fibertune::Error saying HDF5 support was not built (unavailable.cpp). The choice is recorded
# on the target for the tests (property FIBERTUNE_HAVE_HDF5).
#
# pkg-config first (Debian ships hdf5.pc); FindHDF5 otherwise, which try-compiles C and so
# needs the C language enabled (the project itself is CXX only).
find_package(PkgConfig QUIET)
if(FIBERTUNE_MINIMAL)
  set(FIBERTUNE_HDF5_FOUND FALSE)
elseif(PkgConfig_FOUND)
  pkg_check_modules(FIBERTUNE_HDF5 QUIET IMPORTED_TARGET GLOBAL hdf5)
endif()
if(FIBERTUNE_HDF5_FOUND)
  set(FIBERTUNE_HDF5_TARGET PkgConfig::FIBERTUNE_HDF5)
elseif(NOT FIBERTUNE_MINIMAL)
  include(CheckLanguage)
  check_language(C)
  if(CMAKE_C_COMPILER)
    enable_language(C)
    find_package(HDF5 QUIET COMPONENTS C)
    if(HDF5_FOUND AND TARGET hdf5::hdf5)
      set(FIBERTUNE_HDF5_FOUND TRUE)
      set(FIBERTUNE_HDF5_TARGET hdf5::hdf5)
      set(FIBERTUNE_HDF5_VERSION ${HDF5_VERSION})
    endif()
  endif()
endif()

if(FIBERTUNE_HDF5_FOUND)
  message(STATUS "fibertune: HDF5 ${FIBERTUNE_HDF5_VERSION} (LIBERO HDF5 reading is on)")
  add_library(fibertune_hdf5 STATIC hdf5.cpp types.cpp)
  target_link_libraries(fibertune_hdf5 PRIVATE ${FIBERTUNE_HDF5_TARGET})
else()
  set(FIBERTUNE_HDF5_FOUND FALSE)
  fibertune_component_off("LIBERO HDF5 reading" "HDF5 (Debian: libhdf5-dev)")
  add_library(fibertune_hdf5 STATIC unavailable.cpp types.cpp)
endif()
target_link_libraries(fibertune_hdf5 PUBLIC fibertune_base)
# For the tests, which write HDF5 files through the C API: whether it is on and its (global)
# imported target.
set_target_properties(fibertune_hdf5 PROPERTIES FIBERTUNE_HAVE_HDF5 "${FIBERTUNE_HDF5_FOUND}"
                                                FIBERTUNE_HDF5_TARGET "${FIBERTUNE_HDF5_TARGET}")
