"""`smnet eval`'s outputs for any predictor: scores, predictions CSV, error maps, reproduction.

    summary = eval_report(predictor, "train.h5", out_dir, split="test")

writes into `out_dir`: scores.json, predictions.csv (true and predicted command per actuator),
actuator_error.png (the paper's Fig. 3b/3f layout), and for a device with a forward model
reproduction.csv (Chamfer, Hausdorff, mean point error per sample) and point_error.png (30x30
cells per face). Existing files are refused unless `force`, before any work is done. Torch-free:
the predictor decides what runs the model (checkpoint or ONNX).
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from smnet_cli.atomic import atomic_folder, atomic_open, check_output, final_path
from smnet_cli.evaluation import plots
from smnet_cli.evaluation.evaluate import Predictor, evaluate
from smnet_cli.log import info, progress, warn
from smnet_cli.options.eval import EvalOptions
from smnet_cli.structure.batches import TrainData

FILES = {
    "scores": "scores.json",
    "predictions": "predictions.csv",
    "actuator_map": "actuator_error.png",
    "reproduction": "reproduction.csv",
    "point_map": "point_error.png",
}


def check_outputs(out_dir: str | os.PathLike, force: bool) -> Path:
    """Refuse existing outputs (unless force) and a missing parent folder, before heavy work."""
    from smnet_cli.errors import UsageError

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: exists and is not a folder", hint="choose another -o folder")
    if out.is_dir():
        for name in FILES.values():
            check_output(out / name, force)
    elif not (out.parent if str(out.parent) else Path(".")).is_dir():
        raise UsageError(f"{out}: folder {out.parent} does not exist", hint="create it first")
    else:  # made later: its parent must take it (read-only, immutable) before the work
        check_output(out, force)
    return out


def check_fits(
    trainset: str | os.PathLike,
    device: str | None,
    n_actuators: int | None,
    n_points: int | None = None,
) -> None:
    """Refuse a training set of another device, actuator count or (for a model of fixed input
    size) point count than the model's, naming both, before any model runs on it."""
    from smnet_cli.errors import InputError
    from smnet_cli.io.datasets.trainset import TrainSet

    with TrainSet(trainset) as ts:
        theirs = (ts.meta.device_spec or {}).get("name") or ts.meta.device
        a, n = ts.meta.n_actuators, ts.n_points
    if (n_actuators is not None and n_actuators != a) or (device and theirs and device != theirs):
        raise InputError(
            f"the model is for {device or 'a device'} ({n_actuators} actuators), the training "
            f"set for {theirs} ({a})",
            trainset,
            hint="evaluate the model on a training set of its own device",
        )
    if n_points is not None and int(n_points) != n:
        raise InputError(
            f"the model takes {int(n_points)} points per cloud, the training set has {n}",
            trainset,
            hint="evaluate on a set preprocessed with the model's --points",
        )


def forward_for(device_spec: dict[str, Any] | None, override: str | None = None):
    """The forward model to reproduce shapes with: `override` (a .npz or a device name), else the
    device's own; None when it has none (the reason is logged)."""
    from smnet_cli.devices import Device
    from smnet_cli.errors import SmnetError
    from smnet_cli.solver.bases import checking_forward, load_forward

    if override is not None:
        return load_forward(override)
    spec = device_spec or {}
    if not spec.get("forward") and not spec.get("extra", {}).get("variant_of"):
        info("no reproduction error: the device has no forward model (pass --forward FILE.npz)")
        return None
    try:
        fm, note = checking_forward(Device.from_dict(spec))
        if note:
            info(note)
        return fm
    except SmnetError as err:
        warn(f"no reproduction error: {err}")
        return None


def eval_report(
    predictor: Predictor,
    trainset: str | os.PathLike | TrainData,
    out_dir,
    opts: EvalOptions | None = None,
    *,
    source: dict[str, Any] | None = None,
    **kw,
) -> dict[str, Any]:
    """Evaluate and write every output; returns the JSON summary (also scores.json).

    Without `opts`, EvalOptions(**kw) (split=..., force=...); `source` is merged into the
    summary (the checkpoint, its epoch and seed)."""
    opts = opts or EvalOptions(**kw)
    split, force, reproduce = opts.split, opts.force, opts.reproduce
    out = check_outputs(out_dir, force)
    data = trainset if isinstance(trainset, TrainData) else TrainData.open(trainset)
    fwd = forward_for(data.device_spec, opts.forward) if reproduce else None
    ev = evaluate(predictor, data, split, batch_size=opts.batch_size, cache_dir=opts.cache_dir)
    with atomic_folder(out, force, list(FILES.values()), "-o") as staged:  # all files or none
        return _write(predictor, data, ev, fwd, staged, opts, source)


def _write(predictor, data: TrainData, ev, fwd, out: Path, opts: EvalOptions, source) -> dict:
    """Write the report's files into `out` (the temporary folder); the summary names each file
    where it will be."""
    split, force, reproduce = opts.split, opts.force, opts.reproduce
    spec = data.device_spec or {}
    names = [a["name"] for a in spec.get("actuators", [])]
    if len(names) != data.n_actuators:
        names = [f"a{i}" for i in range(data.n_actuators)]
    files = {}

    path = out / FILES["predictions"]
    with atomic_open(path, "w", force=force, newline="") as f:
        w = csv.writer(f)
        w.writerow(
            ["sample", "trial_id"] + [f"true_{n}" for n in names] + [f"pred_{n}" for n in names]
        )
        for i, yt, yp in zip(ev.indices, ev.y_true, ev.y_pred, strict=True):
            w.writerow(
                [int(i), data.trial_id[i]] + [f"{v:.6g}" for v in yt] + [f"{v:.6g}" for v in yp]
            )
    files["predictions"] = str(final_path(path))
    title = (
        f"{predictor.model_name}: mean |error| per actuator ({split}, {len(ev.indices)} samples)"
    )
    files["actuator_map"] = str(
        final_path(
            plots.actuator_error_map(
                ev.per_actuator, spec, out / FILES["actuator_map"], title=title, force=force
            )
        )
    )

    summary: dict[str, Any] = {
        "model": predictor.model_name,
        "data": str(data.path),
        "split": split,
        "n_samples": int(len(ev.indices)),
        "scores": ev.scores,
        "per_actuator_mae": {n: float(v) for n, v in zip(names, ev.per_actuator, strict=True)},
        **(source or {}),
    }
    if fwd is not None:
        summary["reproduction"] = _reproduction(ev, data, fwd, out, force, files)
    elif reproduce:
        summary["reproduction"] = None
    summary["files"] = files
    path = out / FILES["scores"]
    with atomic_open(path, "w", force=force) as f:
        json.dump({**summary, "files": {**files, "scores": str(final_path(path))}}, f, indent=2)
        f.write("\n")
    summary["files"]["scores"] = str(final_path(path))
    return summary


def _reproduction(ev, data: TrainData, forward, out: Path, force: bool, files: dict) -> dict:
    from smnet_cli.evaluation.reproduction import reproduce

    spec = data.device_spec or {}
    if forward.n_actuators != data.n_actuators:
        warn(
            f"forward model has {forward.n_actuators} actuators, the data {data.n_actuators}: "
            "no reproduction error"
        )
        return None
    unit = spec.get("length_unit", "m")
    with progress("Reproducing shapes", len(ev.indices)) as advance:
        rep = reproduce(
            ev.y_true,
            ev.y_pred,
            data.trial_index[ev.indices],
            forward,
            data.source.get("path"),
            tuple(spec.get("command_range", (-1, 1))),
            unit,
            advance,
        )
    path = out / FILES["reproduction"]
    with atomic_open(path, "w", force=force, newline="") as f:
        w = csv.writer(f)
        w.writerow(
            ["sample", "trial_id", f"chamfer_{unit}2", f"hausdorff_{unit}", f"point_error_{unit}"]
        )
        for i, p in zip(ev.indices, rep.per_sample, strict=True):
            w.writerow(
                [
                    int(i),
                    data.trial_id[i],
                    f"{p['chamfer']:.6g}",
                    f"{p['hausdorff']:.6g}",
                    f"{p['point_error']:.6g}",
                ]
            )
    files["reproduction"] = str(final_path(path))
    files["point_map"] = str(
        final_path(
            plots.point_error_map(
                rep.rest,
                rep.point_error,
                spec,
                out / FILES["point_map"],
                unit=unit,
                force=force,
                title=f"reproduction error, {len(ev.indices)} samples (30x30 cells per face)",
            )
        )
    )
    size = float(spec.get("size") or np.ptp(rep.rest, axis=0).max())
    info(
        f"reproduction ({rep.summary['truth']}): Chamfer {rep.summary['chamfer']:.3g} {unit}^2, "
        f"Hausdorff {rep.summary['hausdorff']:.3g} {unit} "
        f"({100 * rep.summary['hausdorff'] / size:.2f}% of the device size)"
    )
    return {**rep.summary, "device_size": size}
