"""FEA exports: readers (one module per format), the reader registry, and writers.

`base` (`NodalData`, node keys), `registry` (extension -> candidate readers, sniffing,
`--format`), `abaqus_rpt`, `abaqus_inp`, `comsol`, `paper_csv` (readers), `units` (length units),
`abaqus_rpt_writer` (the one `.rpt` writer), `export` (simulated trials written as FEA exports).
A new format: a module here with `read_buffer`/`sniff`, and one line in `registry.READERS`.
"""
