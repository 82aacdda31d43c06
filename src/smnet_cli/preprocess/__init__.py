"""Preprocessing: FEA surfaces and scans into the normalised clouds a model reads.

`cloud` is the one preprocessing function (outliers, alignment, voxel mean, N points, frame,
normalisation), applied alike to a training sample and to a user's scan from the record a training
set stores; `dataset` is the `smnet preprocess` driver (raw HDF5 in, training set out, streamed in
chunks, `--jobs`).
"""
