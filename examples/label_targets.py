"""Sculpted targets labelled by the closed loop: a raw dataset to train a network on shapes
beyond the device's reach (used by train_shipped_models.sh for ionic3d).

    python examples/label_targets.py ionic3d --regime all-over --seed 31002 -n 3000 \\
        --voxel 0.00875 --points 2048 -o labelled.h5

`smnet targets DEVICE` (a training seed: never a held-out one of bench/harness.py) draws the
shapes; each target's surface nodes go to `smnet invert` (the shipped model refined through the
device's forward model, its default), and its answer becomes the target's commands. A network
trained on simulated trials alone learns commands for shapes the device can take; on targets
beyond its reach its answer correlated 0.1-0.4 with the closed loop's (ionic3d, shaped all over),
and was further than the rest shape on some. Targets whose surface keeps fewer than `--points`
after the training set's voxel averaging are left out (`smnet preprocess` would refuse them), and
so are those invert refuses (a body pressed or bulged past the extents of the device's training
data), named in the output's `refused_by_invert`.
The output merges with simulated trials: `smnet ingest --merge sim.h5 labelled.h5 -o mix.h5`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from smnet_cli.devices import get_device
from smnet_cli.io.commands.reader import read_commands
from smnet_cli.io.datasets.raw import RawDataset, RawDatasetWriter
from smnet_cli.preprocess.dataset import point_counts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("device")
    ap.add_argument("-n", type=int, required=True, help="targets to draw")
    ap.add_argument("--seed", type=int, required=True, help="the targets' seed (a training one)")
    ap.add_argument("--regime", default="features", choices=["features", "all-over"])
    ap.add_argument("--voxel", default="auto", help="the training set's `preprocess --voxel`")
    ap.add_argument("--points", type=int, default=2048, help="its `preprocess --points`")
    ap.add_argument("--model", type=Path, help="label with this ONNX model (default: shipped)")
    ap.add_argument("-o", "--output", type=Path, required=True)
    args = ap.parse_args(argv)
    if args.output.exists():
        sys.exit(f"{args.output}: exists; remove it or choose another -o")

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        targets, clouds = tmp / "targets.h5", tmp / "clouds"
        smnet("targets", args.device, "-n", args.n, "--seed", args.seed, "--regime",
              args.regime, "-o", targets)  # fmt: skip
        counts = point_counts(targets, voxel=args.voxel)
        with RawDataset(targets) as ds:
            rest, meta, ids = ds.rest, ds.meta, ds.trial_ids
            inst, label = ds.node_instance, ds.node_label
            disp = ds.displacement(slice(None))  # (K, n, 3)
        keep = np.flatnonzero(counts >= args.points)
        clouds.mkdir()
        for i in keep:  # the surface nodes, as the training set's clouds are drawn from them
            np.save(clouds / f"{ids[i]}.npy", (rest + disp[i]).astype(np.float32))
        answers = tmp / "labels.csv"
        model = ["--mech", args.device] if args.model is None else ["--model", args.model]
        # --skip-bad: a target invert refuses (a body pressed or bulged past the extents of the
        # device's training data) is left out, not the whole set
        smnet("invert", clouds, *model, "--wide", "--skip-bad", "-o", answers, "--force")
        names = [a.name for a in get_device(args.device).actuators]
        rows, cmds, _ = read_commands(answers, names)  # invert's CSV: one row per scan answered
        by_scan = {Path(r).stem: c for r, c in zip(rows, cmds, strict=True)}
        refused = [i for i in keep if ids[i] not in by_scan]
        keep = np.array([i for i in keep if ids[i] in by_scan], dtype=int)
        commands = np.stack([by_scan[ids[i]] for i in keep]).astype(np.float32)  # (K', A)

    extra = {
        **meta.extra,
        "kind": "labelled-targets",
        "labelled": True,
        "labels": f"smnet invert {' '.join(map(str, model))} (default closed loop) on each "
        "target's surface nodes",
        "dropped_below_points": int(len(ids) - len(keep) - len(refused)),
        "refused_by_invert": [ids[i] for i in refused],
    }
    meta = dataclasses.replace(meta, extra=extra, command_line=" ".join(sys.argv))
    names = [f"{args.regime}-{args.seed}-{ids[i]}" for i in keep]  # unique beside sim trials
    with RawDatasetWriter(args.output, rest, inst, label, len(keep), meta) as w:
        w.write(0, disp[keep].astype(np.float32), commands, names)
    print(json.dumps({"output": str(args.output), "targets": int(len(ids)),
                      "labelled": int(len(keep)), "refused": len(refused)}))  # fmt: skip
    return 0


def smnet(*args) -> None:
    subprocess.run(["smnet", *map(str, args), "-q"], check=True)


if __name__ == "__main__":
    sys.exit(main())
