"""How the shipped models cope with what real scans do: scanner noise and a small misalignment.

For each shipped model: K target shapes at seeded random commands (the device's forward model;
thermal: the nonlinear FEA it was trained on), each disturbed by Gaussian noise (mm) or a rotation
about a random axis, then inverted by the network alone, the network + `--refine`, and for the
rotation also with `--align`. Prints the command MAE per case.

    python bench/robustness.py [--devices thermal pneumatic ...] [-k 8] [--seed 99]
    python bench/robustness.py --devices thermal --models anchored=a.onnx smnet-s=s.onnx
    python bench/robustness.py --devices pneumatic -k 2        # a quick look

--models compares exported networks of one device (LABEL=FILE.onnx, side by side on the same
shapes and disturbances) instead of the shipped ones.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")


def shapes(name: str, commands: np.ndarray) -> np.ndarray:
    """(K, n, 3) true surfaces in metres."""
    if name == "thermal":
        from smnet_cli.sim.thermal_nl import ThermalNL, output_rest

        model, rest = ThermalNL(2), output_rest()
        return np.stack([rest + model.surface(c)[0] for c in commands])
    from smnet_cli.solver.bases import load_forward

    return load_forward(name).shape(commands)


def rotation(rng, degrees: float) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    t = np.radians(degrees)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k


def invert(pred, loop, cloud: np.ndarray, align: bool, refine: bool, seed: int) -> np.ndarray:
    from smnet_cli.runtime.scan import prepare

    prep = prepare(cloud, pred.meta, align=align, seed=seed)
    c, _ = pred.clip(pred.run([pred.structure(prep.points)]))
    return loop.run(prep.points, c[0]).commands if refine else c[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--devices", nargs="*", default=None)
    ap.add_argument("-k", type=int, default=8, help="target shapes per device")
    ap.add_argument("--seed", type=int, default=99)
    ap.add_argument("--models", nargs="*", default=None, help="LABEL=FILE.onnx (one device)")
    args = ap.parse_args()

    from smnet_cli.devices import get_device
    from smnet_cli.runtime import load_model
    from smnet_cli.runtime.shipped import shipped_names
    from smnet_cli.solver.bases import load_forward
    from smnet_cli.solver.closed_loop import ClosedLoop

    cases = [
        ("clean", 0.0, 0.0, False),
        ("noise 0.05 mm", 0.05, 0.0, False),
        ("noise 0.1 mm", 0.1, 0.0, False),
        ("noise 0.2 mm", 0.2, 0.0, False),
        ("rotated 3 deg", 0.0, 3.0, False),
        ("rotated 3 deg, --align", 0.0, 3.0, True),
    ]
    print(f"{'model':10s} {'case':24s} {'network MAE':>12s} {'+ refine MAE':>13s}")
    if args.models:
        if not args.devices or len(args.devices) != 1:
            ap.error("--models needs exactly one --devices NAME")
        runs = [(lab, args.devices[0], load_model(f)) for lab, f in
                (m.split("=", 1) for m in args.models)]  # fmt: skip
    else:
        runs = [(n, n, load_model(mech=n)) for n in args.devices or shipped_names()]
    for label_, name, pred in runs:
        dev = get_device(name)
        loop = ClosedLoop(load_forward(name), pred.meta.preprocess, pred.meta.command_range)
        rng = np.random.default_rng(args.seed)
        truth = rng.uniform(*dev.command_range, (args.k, dev.n_actuators))
        t0 = time.perf_counter()
        true_shapes = shapes(name, truth)
        for label, noise_mm, deg, align in cases:
            errs = {False: [], True: []}
            for i, (c, x) in enumerate(zip(truth, true_shapes, strict=True)):
                r = np.random.default_rng([args.seed, i])
                cloud = x + r.normal(0, noise_mm * 1e-3, x.shape) if noise_mm else x
                if deg:
                    cloud = cloud @ rotation(r, deg).T
                for refine in (False, True):
                    got = invert(pred, loop, cloud, align, refine, seed=i)
                    errs[refine].append(np.abs(got - c).mean())
            print(
                f"{label_:10s} {label:24s} {np.mean(errs[False]):12.4f} {np.mean(errs[True]):13.4f}"
            )
        print(f"{label_:10s} ({args.k} shapes of {name}, {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
