# NumPy formats (.npy, .npz, pickled object arrays), torch-free; DEFLATED .npz members
# (np.savez_compressed) through zlib.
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
target_link_libraries(fibertune_numpy PRIVATE ZLIB::ZLIB)
