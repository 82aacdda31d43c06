"""PyTorch models: layers (KPConv, PointNet++), SMNet, the paper's baselines, `anchored`.

Import `smnet_cli.models.registry` for `build_model`; this package needs the `train` extra.
"""
