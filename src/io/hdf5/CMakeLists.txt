# fibertune_hdf5: reading HDF5 files (LIBERO demos) through libhdf5, optional.
