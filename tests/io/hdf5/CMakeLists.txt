# The HDF5 reader. Without libhdf5 the test still builds and checks the "not built" error; the
# tests that write files through libhdf5's C API are compiled only when it is present.
get_target_property(FIBERTUNE_HDF5_ON fibertune_hdf5 FIBERTUNE_HAVE_HDF5)
get_target_property(FIBERTUNE_HDF5_LIB fibertune_hdf5 FIBERTUNE_HDF5_TARGET)
fibertune_add_test(NAME hdf5_test LABEL unit
  SOURCES hdf5_test.cpp
  LIBS fibertune_hdf5)
if(FIBERTUNE_HDF5_ON AND TARGET "${FIBERTUNE_HDF5_LIB}")
  target_link_libraries(hdf5_test PRIVATE ${FIBERTUNE_HDF5_LIB})
  target_compile_definitions(hdf5_test PRIVATE FIBERTUNE_TEST_HAVE_HDF5=1)
else()
  message(STATUS "fibertune: hdf5_test checks only the 'not built' error (no libhdf5)")
endif()
