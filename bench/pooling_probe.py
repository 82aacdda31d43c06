"""What can a network that averages per-point features over the cloud read? A linear probe.

SMNet ends with a mean over each cloud's points; before that, KPConv and the first set
abstraction see only relative positions. Here each point gets W random ReLU features of one
reading (its coordinates, its offset from the nearest rest-surface point, or both), the features
are averaged over the cloud, and a ridge regression from those W numbers to the commands is
fitted on the training clouds and scored (R2) on the test split. A reading whose average cannot
tell which actuator moved scores about 0 however it is trained; one that can scores well above.
With a fixed node order, ridge on the node coordinates themselves (the `linear` model's
reading) says how linear the device is.

    python bench/pooling_probe.py train_fixed.h5 --clouds 600      # results.md, SMNet on thermal-nl
"""

from __future__ import annotations

import argparse

import h5py
import numpy as np

from smnet_cli.geometry.neighbors import SupportIndex

READINGS = ("xyz", "offset", "xyz+offset")


def readings(points: np.ndarray, rest: SupportIndex, rest_pts: np.ndarray) -> dict:
    """Per-point inputs of one cloud: (N, 3) coordinates, (N, 3) offsets, (N, 6) both."""
    offset = points - rest_pts[rest.knn(points, 1)[0][:, 0]]  # (N, 3)
    return {"xyz": points, "offset": offset, "xyz+offset": np.c_[points, offset]}


def pooled(clouds: np.ndarray, rest_pts: np.ndarray, width: int, seed: int) -> dict:
    """(B, W) mean-pooled random ReLU features per reading, the same random layer for every cloud."""
    rng = np.random.default_rng(seed)
    layers = {
        k: (rng.normal(size=(3 + 3 * (k == "xyz+offset"), width)), rng.normal(size=width) * 0.5)
        for k in READINGS
    }
    index = SupportIndex(rest_pts)
    out: dict[str, list] = {k: [] for k in READINGS}
    for pts in clouds:  # (N, 3)
        for k, x in readings(np.asarray(pts, np.float64), index, rest_pts).items():
            w, b = layers[k]
            out[k].append(np.maximum(x @ w + b, 0.0).mean(axis=0))  # (W,)
    return {k: np.array(v) for k, v in out.items()}


def ridge_r2(x_tr, y_tr, x_te, y_te, lams=(1e-4, 1e-3, 1e-2, 1e-1, 1.0)) -> float:
    """Best test R2 (mean over commands) of a ridge fit over a few strengths, on standardised x."""
    mu, sd = x_tr.mean(0), x_tr.std(0) + 1e-9
    a, b = (x_tr - mu) / sd, (x_te - mu) / sd
    gram, ym = a @ a.T, y_tr.mean(0)
    best = -np.inf
    for lam in lams:  # dual form: cheap when features outnumber clouds
        alpha = np.linalg.solve(gram + lam * len(a) * np.eye(len(a)), y_tr - ym)
        pred = b @ (a.T @ alpha) + ym
        r2 = 1 - ((pred - y_te) ** 2).sum(0) / np.maximum(
            ((y_te - y_te.mean(0)) ** 2).sum(0), 1e-12
        )
        best = max(best, float(r2.mean()))
    return best


def probe(path: str, clouds: int = 600, test: int = 200, width: int = 256, seed: int = 0) -> dict:
    with h5py.File(path, "r") as f:
        split = f["split"][:]
        tr = np.flatnonzero(split == 0)[:clouds]
        te = np.flatnonzero(split == 1)[:test]
        pts, cmd, rest = f["points"], f["commands"][:], f["rest_points"][:].astype(np.float64)
        x_tr, x_te = pts[tr].astype(np.float64), pts[te].astype(np.float64)
        fixed = "node_index" in f
    rows = {}
    if fixed:  # every cloud the same nodes in the same order: the flattened coordinates
        rows["node coordinates (fixed order), ridge"] = ridge_r2(
            x_tr.reshape(len(tr), -1), cmd[tr], x_te.reshape(len(te), -1), cmd[te]
        )
    f_tr, f_te = pooled(x_tr, rest, width, seed), pooled(x_te, rest, width, seed)
    for k in READINGS:
        rows[f"mean of {width} random ReLU features of {k}"] = ridge_r2(
            f_tr[k], cmd[tr], f_te[k], cmd[te]
        )
    return {"clouds": len(tr), "test": len(te), "rows": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trainset")
    ap.add_argument("--clouds", type=int, default=600, help="training clouds for the ridge fits")
    ap.add_argument("--test", type=int, default=200)
    ap.add_argument("--width", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    res = probe(args.trainset, args.clouds, args.test, args.width, args.seed)
    print(
        f"{res['clouds']} training clouds, {res['test']} test clouds; test R2 of a linear read-out"
    )
    for name, r2 in res["rows"].items():
        print(f"  {name:<55} {r2:7.3f}")


if __name__ == "__main__":
    main()
