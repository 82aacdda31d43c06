"""PyTorch models: layers (KPConv, PointNet++), SMNet, the paper's baselines, `anchored`.

`registry.build_model` builds one by name from the model table (`smnet_cli.specs`); every
module imports torch at the top, so this package needs the `train` extra: importing it without
torch raises `MissingDependencyError` (exit 3, with the install hint).
"""

from smnet_cli.errors import require

require("torch", "train", "smnet_cli.models")
