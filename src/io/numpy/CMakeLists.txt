# NumPy formats (.npy, .npz, pickled object arrays), torch-free. zlib is optional: without it
# DEFLATED .npz members (np.savez_compressed) fail at run time with a message saying so.
add_library(fibertune_numpy STATIC
  array.cpp
  deflate.cpp
  dtype.cpp
  header_literal.cpp
  npy.cpp
  npz.cpp
  pickle.cpp
  py_value.cpp
  zip.cpp
)
target_link_libraries(fibertune_numpy PUBLIC fibertune_base)

find_package(ZLIB QUIET)
if(ZLIB_FOUND)
  target_link_libraries(fibertune_numpy PRIVATE ZLIB::ZLIB)
  target_compile_definitions(fibertune_numpy PRIVATE FIBERTUNE_HAVE_ZLIB=1)
else()
  message(STATUS "fibertune: zlib not found (Debian: zlib1g-dev); DEFLATED npz members are off")
endif()
