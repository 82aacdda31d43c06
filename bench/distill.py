"""Teach a network the closed loop's answers: label sculpted targets with `invert --refine`'s
commands, and mix them into a training set (issue 12, an experiment before any product change).

    python bench/distill.py label targets.h5 --mech pneumatic -o labelled.h5   # NaN -> commands
    python bench/distill.py mix raw.h5 labelled.h5 -o mixed_raw.h5            # one raw set
    smnet preprocess mixed_raw.h5 -o mixed.h5 ...; smnet train mixed.h5 ...    # as usual

A uniformly drawn command makes a shape the device can reach; a sculpted target (`smnet targets`)
is often out of reach, and the commands worth learning for it are those of the nearest reachable
shape, which the closed loop finds (from the shipped network's answer and from zero, the closer
kept) and label regression can then teach. Each target's clean surface nodes are prepared like a
scan (the shipped model's recorded preprocessing, seed = the target's index), so the label is the
answer `smnet invert --refine` gives for it. One thread; ~0.3 s per target.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def label(targets: Path, mech: str, out: Path, limit: int | None) -> None:
    from smnet_cli.io.datasets.raw import RawDataset, RawDatasetWriter
    from smnet_cli.runtime import load_model
    from smnet_cli.runtime.reproduce import load_forward_for
    from smnet_cli.runtime.scan import prepare
    from smnet_cli.solver.closed_loop import ClosedLoop

    pred = load_model(REPO / "src/smnet_cli/assets/models" / f"{mech}.onnx", threads=1)
    fm = load_forward_for(pred.meta, None)
    loop = ClosedLoop(fm, pred.meta.preprocess, pred.meta.command_range)
    t0 = time.perf_counter()
    with RawDataset(targets) as ds:
        n = ds.n_trials if limit is None else min(limit, ds.n_trials)
        commands = np.empty((n, pred.meta.n_actuators))
        won = {"network": 0, "zero": 0}
        for i in range(n):
            prep = prepare(ds.positions(i), pred.meta, seed=i, name=f"target {i}")
            c, _ = pred.clip(pred.run([pred.structure(prep.points)]))  # (1, A)
            start, res, _ = loop.best_of(prep.points, {"network": c[0], "zero": None})
            commands[i] = res.commands
            won[start] += 1
            if (i + 1) % 200 == 0:
                print(f"  {i + 1}/{n} labelled, {(time.perf_counter() - t0) / (i + 1):.2f} s each")
        meta = dataclasses.replace(
            ds.meta,
            command_line=f"bench/distill.py label {targets} --mech {mech}",
            extra={**ds.meta.extra, "labels": f"invert --refine with the shipped {mech} model"},
        )
        with RawDatasetWriter(out, ds.rest, ds.node_instance, ds.node_label, n, meta) as w:
            w.write(0, ds.displacement(slice(0, n)), commands, ds.trial_ids[:n])
    print(
        f"wrote {out}: {n} targets labelled in {time.perf_counter() - t0:.0f} s; start won: {won}"
    )


def mix(inputs: list[Path], out: Path) -> None:
    from smnet_cli.io.datasets.raw import RawDataset, RawDatasetWriter

    dss = [RawDataset(p) for p in inputs]
    first = dss[0]
    for ds in dss[1:]:
        if ds.n_nodes != first.n_nodes or not np.allclose(ds.rest, first.rest, atol=1e-9):
            raise SystemExit(f"{ds.path}: another device's nodes than {first.path}")
    total = sum(ds.n_trials for ds in dss)
    meta = dataclasses.replace(
        first.meta,
        command_line="bench/distill.py mix " + " ".join(map(str, inputs)),
        extra={**first.meta.extra, "mixed_from": [str(p) for p in inputs]},
    )
    with RawDatasetWriter(out, first.rest, first.node_instance, first.node_label, total, meta) as w:
        at = 0
        for k, ds in enumerate(dss):
            ids = [f"{k}:{t}" for t in ds.trial_ids]
            w.write(at, ds.displacement(slice(None)), ds.commands, ids)
            at += ds.n_trials
    for ds in dss:
        ds.close()
    print(f"wrote {out}: {total} trials from {len(dss)} sets")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("label")
    a.add_argument("targets", type=Path)
    a.add_argument("--mech", required=True)
    a.add_argument("-o", "--output", type=Path, required=True)
    a.add_argument("--limit", type=int)
    b = sub.add_parser("mix")
    b.add_argument("inputs", type=Path, nargs="+")
    b.add_argument("-o", "--output", type=Path, required=True)
    args = ap.parse_args(argv)
    if args.cmd == "label":
        label(args.targets, args.mech, args.output, args.limit)
    else:
        mix(args.inputs, args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
