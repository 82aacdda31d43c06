"""Training and evaluation: the train loop, metrics, checkpoints, DDP, plots.

`metrics`, `plots` and `evaluate` import no torch at module level (the ONNX evaluation path uses
them); `loop`, `checkpoint` and `distributed` need the `train` extra.
"""
