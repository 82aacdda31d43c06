"""Training, torch side: the train loop, checkpoints, the torch predictor, DDP, ONNX export.

`loop` (`smnet train`: epochs, budgets, resumes, evaluations), `optim` (each model's optimiser
and schedule), `checkpoint` (save/load with `weights_only=True`), `predictor` (a torch model as
an evaluation predictor), `distributed` (torchrun / DDP), `runs` (run folders, metrics.csv),
`export` (torch -> ONNX with metadata, parity-checked against torch). Every module may import
torch at the top: importing this package without it raises `MissingDependencyError` (exit 3,
with the install hint). What needs no torch lives in `evaluation/` and `structure/`.
"""

from smnet_cli.errors import require

require("torch", "train", "smnet_cli.training (train, checkpoints, export)")
