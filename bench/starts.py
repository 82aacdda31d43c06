"""The closed loop from each start alone: iterations, seconds and rest ratio from the network's
answer, from zero commands and from both (invert's default), on held-out sculpted targets.

    python bench/starts.py --mechs ionic3d                       # 10 targets of each regime
    python bench/starts.py --mechs ionic3d --model ionic3d=old.onnx

A network whose answer lies nearer the loop's end is a warm start: fewer iterations to the same
end. One thread; the ratio is the loop's own (`rest_ratio` of `smnet invert --json`, in the frame
the loop matched in), so compare rows of one run. `--model MECH=FILE` adds that ONNX model's
rows beside the shipped one's.
"""

from __future__ import annotations

import argparse
import io
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402  (the held-out targets, as real_scans makes them)

STARTS = (("network",), ("zero",), ("network", "zero"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mechs", nargs="+", default=["thermal", "pneumatic", "ionic3d"])
    ap.add_argument("--targets", type=int, default=10, help="held-out targets per regime")
    ap.add_argument("--model", action="append", default=[], metavar="MECH=FILE")
    args = ap.parse_args(argv)

    from smnet_cli.io.commands.writer import CommandWriter
    from smnet_cli.options.invert import Options
    from smnet_cli.runtime import load_model
    from smnet_cli.runtime.invert import invert_scans

    extra = harness.parse_models(args.model)
    print(f"{'regime':9s} {'device':9s} {'model':8s} {'starts':13s} iterations  seconds  ratio")
    with tempfile.TemporaryDirectory() as tmp:
        for regime, seed in harness.HELD_OUT.items():
            for mech in args.mechs:
                where = Path(tmp) / f"{regime}_{mech}"
                where.mkdir()
                scans = [
                    str(p) for p in harness.sculpt(mech, args.targets, seed, where, regime).scans
                ]
                models = {"shipped": None, **({"--model": extra[mech]} if mech in extra else {})}
                for label, path in models.items():
                    pred = load_model(model=path, mech=None if path else mech, threads=1)
                    for starts in STARTS:
                        out = CommandWriter(io.StringIO(), pred.meta.device_spec, wide=True)
                        res = invert_scans(pred, scans, out, Options(starts=starts))
                        it = np.mean([r["refine"]["iterations"] for r in res])
                        sec = np.mean([r["refine"]["seconds"] for r in res])
                        ratio = np.mean([r["rest_ratio"] for r in res])
                        print(f"{regime:9s} {mech:9s} {label:8s} {'+'.join(starts):13s} "
                              f"{it:10.1f}  {sec:7.3f}  {ratio:.3f}", flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
