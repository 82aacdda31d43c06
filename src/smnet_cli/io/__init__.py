"""Readers and writers: one module per format, plus the HDF5 dataset API (`io.hdf5`)."""
