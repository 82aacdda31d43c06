"""Scoring, torch-free: what `smnet eval` and `smnet compare` compute, draw and tabulate.

`metrics` (MSE / MAE / R2 over commands), `evaluate` (any predictor over a training set's split),
`onnx` (an exported model as that predictor), `reproduction` (predicted commands pushed through the
forward model, against the true shapes), `report` (the eval folder: scores, error maps, JSON),
`plots` (learning curves, error maps, comparison bars), `comparison` (run folders side by side:
`eval --compare`), `shapes` (pairs of clouds: Chamfer, Hausdorff, complexity: `smnet compare`).
A checkpoint's torch predictor lives in `training.predictor`; this package never imports torch.
"""
