"""The project's HDF5 files: `raw` (the raw dataset: rest, displacements, commands, provenance),
`trainset` (the preprocessed training set), and `h5base` (what both share: the atomic writer,
provenance attributes, string datasets, schema checks)."""
