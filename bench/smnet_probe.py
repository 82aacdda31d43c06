"""What does an untrained SMNet's read-out see? A linear probe of its features.

`bench/pooling_probe.py` asks what a mean of one random layer's features can read. This asks the
same of SMNet itself, at random initialisation (BatchNorm statistics of one batch of training
clouds), where a linear read-out fitted on the training clouds is scored (test R2) on the test
split:

- `readout=mean` (the paper's): the cloud mean of the last per-point features, (B, C), ridge to
  all commands. About 0 means the mean has lost which actuator moved.
- `readout=anchors`: the token of each actuator (models/readouts.py), (B, A, W) before the
  position is added, and ONE ridge shared by all actuators from token_a to command_a: the
  question the shared head asks. Well above 0 means the located features carry the command.

    python bench/smnet_probe.py train_fixed.h5 --model smnet-s --clouds 600      # results.md
    python bench/smnet_probe.py train_fixed.h5 --model smnet-s -c readout=anchors --clouds 600
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from pooling_probe import ridge_r2  # noqa: E402

from smnet_cli import structure  # noqa: E402
from smnet_cli.cli.train import parse_config  # noqa: E402
from smnet_cli.models.registry import build_model  # noqa: E402
from smnet_cli.specs import resolve_config  # noqa: E402
from smnet_cli.structure.batches import TrainData  # noqa: E402


def batches(name, cfg, data, idx, size):
    """Collated tensors of the clouds `idx`, `size` at a time."""
    for s in range(0, len(idx), size):
        items = [structure.compute(name, cfg, data.points(int(i))) for i in idx[s : s + size]]
        yield {k: torch.from_numpy(v) for k, v in structure.collate(name, items).items()}


def features(model, name, cfg, data, idx, size=16) -> np.ndarray:
    """(B, C) cloud means (readout=mean) or (B, A, W) actuator tokens (readout=anchors)."""
    out: list[np.ndarray] = []
    if model.readout == "anchors":
        hook = model.head.pool_norm.register_forward_hook(lambda m, i, o: out.append(o.numpy()))
    else:
        hook = model.head.register_forward_hook(lambda m, i, o: out.append(i[0].numpy()))
    with torch.no_grad():
        for t in batches(name, cfg, data, idx, size):
            model(**{n: t[n] for n in model.input_names})
    hook.remove()
    f = np.concatenate(out)  # (B, C) or (B*A, W)
    return f.reshape(len(idx), data.n_actuators, -1) if model.readout == "anchors" else f


def shared_ridge_r2(f_tr, y_tr, f_te, y_te, lams=(1e-3, 1e-2, 1e-1, 1.0, 10.0)) -> float:
    """Best test R2 (mean over actuators) of ONE ridge from token (B, A, W) to command (B, A),
    fitted over all (cloud, actuator) pairs of the training clouds."""
    w = f_tr.shape[-1]
    x_tr, x_te = f_tr.reshape(-1, w).astype(np.float64), f_te.reshape(-1, w).astype(np.float64)
    mu, sd = x_tr.mean(0), x_tr.std(0) + 1e-9
    x_tr, x_te = (x_tr - mu) / sd, (x_te - mu) / sd  # (B*A, W)
    t_tr, t_mean = y_tr.reshape(-1), float(y_tr.mean())
    var = np.maximum(((y_te - y_te.mean(0)) ** 2).sum(0), 1e-12)  # (A,)
    best = -np.inf
    for lam in lams:  # primal form: W is small, pairs are many
        lhs = x_tr.T @ x_tr + lam * len(x_tr) * np.eye(w)
        coef = np.linalg.solve(lhs, x_tr.T @ (t_tr - t_mean))  # (W,)
        pred = (x_te @ coef + t_mean).reshape(y_te.shape)  # (B, A)
        best = max(best, float((1 - ((pred - y_te) ** 2).sum(0) / var).mean()))
    return best


def probe(path, name, overrides, clouds, test, seed) -> dict:
    data = TrainData.open(path)
    cfg = structure.prepare_config(name, resolve_config(name, overrides), data.info())
    tr, te = data.indices("train")[:clouds], data.indices("test")[:test]
    torch.manual_seed(seed)
    model = build_model(name, cfg, data.n_actuators)
    bns = [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    for m in bns:  # BatchNorm statistics of one training batch, as a trained net would have
        m.momentum = 1.0
    first = next(batches(name, cfg, data, tr[:64], 64))
    with torch.no_grad():
        model.train()(**{n: first[n] for n in model.input_names})
    model.eval()
    f_tr, f_te = features(model, name, cfg, data, tr), features(model, name, cfg, data, te)
    y_tr, y_te = data.commands[tr], data.commands[te]  # (B, A)
    if model.readout != "anchors":
        return {"read-out": "cloud mean -> all commands", "r2": ridge_r2(f_tr, y_tr, f_te, y_te)}
    r2 = shared_ridge_r2(f_tr, y_tr, f_te, y_te)
    return {"read-out": "actuator token -> its command, one shared ridge", "r2": r2}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trainset")
    ap.add_argument("--model", default="smnet-s", choices=["smnet", "smnet-s", "smnet-xs"])
    ap.add_argument("-c", "--config", action="append", default=[], help="key=value, as smnet train")
    ap.add_argument("--clouds", type=int, default=600, help="training clouds for the ridge fit")
    ap.add_argument("--test", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0, help="the network's initialisation")
    args = ap.parse_args()
    torch.set_num_threads(1)
    res = probe(
        args.trainset, args.model, parse_config(args.config), args.clouds, args.test, args.seed
    )
    print(
        f"{' '.join([args.model, *args.config])} (untrained, seed {args.seed}): "
        f"{res['read-out']}: test R2 {res['r2']:.3f}"
    )


if __name__ == "__main__":
    main()
