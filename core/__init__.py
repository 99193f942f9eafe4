"""Engine: scene loading, shapes, the Cython core, analysis and HDF5 I/O (numpy + h5py only)."""
