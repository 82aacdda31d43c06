"""Training, torch side: the train loop, checkpoints, the torch predictor, DDP, ONNX export.

`loop` (`smnet train`: epochs, budgets, resumes, evaluations), `options` (a run's options: the
one torch-free module, so that `smnet` builds its command line without torch), `optim` (each
model's optimiser and schedule), `checkpoint` (save/load with `weights_only=True`), `predictor`
(a torch model as an evaluation predictor), `distributed` (torchrun / DDP), `runs` (run folders,
metrics.csv), `export` (torch -> ONNX with metadata, parity-checked against torch). Every other
module may import torch at the top: importing one without torch raises `MissingDependencyError`
(exit 3, with the install hint) before its code runs. What needs no torch lives in
`evaluation/` and `structure/`.
"""

import importlib.abc
import importlib.util
import sys

from smnet_cli.errors import require

TORCH_FREE = {f"{__name__}.options"}


class _NeedsTorch(importlib.abc.MetaPathFinder):
    """Stops the import of a torch module of this package with the install hint, where torch is
    missing (a plain `import torch` inside it would say only "No module named 'torch'")."""

    def find_spec(self, name, path, target=None):
        if name.startswith(f"{__name__}.") and name not in TORCH_FREE:
            require("torch", "train", "smnet_cli.training (train, checkpoints, export)")
        return None  # the normal finders import it


if importlib.util.find_spec("torch") is None:
    sys.meta_path.insert(0, _NeedsTorch())
