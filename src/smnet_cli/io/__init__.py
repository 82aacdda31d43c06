"""Files in and out, by family; every reader gives one-line errors naming the file and line.

`fea/` (FEA exports: Abaqus reports and input decks, COMSOL, the paper's CSVs, and writers),
`datasets/` (the raw and training-set HDF5 files), `commands/` (tables of actuator commands),
`scans` (point clouds and meshes in, PLY out), `text` (bytes -> text for the text readers),
`digest` (a file's sha256).
"""
