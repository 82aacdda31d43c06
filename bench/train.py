"""Training throughput and inference latency at N = 5,048 points: SMNet, its presets, PointNet++,
and side by side a straightforward PointNet++ that samples and groups inside its forward pass.

    python bench/train.py                        # short default run: CPU, 1 thread, a few steps
    python bench/train.py --steps 5 --batch-size 4 --threads 2
    python bench/train.py --device cuda --batch-size 8 --steps 10 --json

Per model: parameters, the numpy structure time per cloud (computed once per sample and cached
in training, so an epoch after the first does not pay it), training samples/s (collate + forward +
backward + SGD step, as the train loop does), and inference ms per cloud (forward alone, and with
the structure a new scan needs). The naive PointNet++ (bench/naive_pointnet2.py) has the same
layers and widths as our `pointnet2`, at full width and at smnet-s's compact width; the ratios
naive/ours are the figures to report. On a GPU it also prints the full smnet's epoch time for
20,000 samples against the paper's ~2,050 s on an RTX 3090. Shared machines are noisy: compare
rows of one run, not across runs.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

A = 152  # thermal / pneumatic actuators
COMPACT = {
    "centroids": [1024, 512, 256],
    "samples": [32, 16, 16],
    "pn_width": 0.25,
    "head": [128, 64],
}  # smnet-s's PointNet++ settings
OURS = {
    "smnet": ("smnet", {}),
    "smnet-s": ("smnet-s", {}),
    "smnet-xs": ("smnet-xs", {}),
    "pointnet2": ("pointnet2", {}),
    "pointnet2-s": ("pointnet2", COMPACT),
}
NAIVE = {
    "pointnet2": {},
    "pointnet2-s": {
        "centroids": (1024, 512, 256),
        "samples": (32, 16, 16),
        "width": 0.25,
        "head": (128, 64),
    },
}
PAPER_EPOCH_S = 2050.0  # the paper's RTX 3090 epoch (20,000 ionic3d samples)


def cube_clouds(k: int, n: int, seed: int = 0) -> list[np.ndarray]:
    """k random deformed cube-surface clouds of n points, max norm 1, float32."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(k):
        p = rng.uniform(-1, 1, (n, 3))
        p[np.arange(n), rng.integers(0, 3, n)] = rng.choice([-1.0, 1.0], n)
        p += 0.05 * np.sin(3 * p[:, [1, 2, 0]] + rng.uniform(0, 6, 3))  # a smooth bulge
        out.append((p / np.linalg.norm(p, axis=1).max()).astype(np.float32))
    return out


def sync(device) -> None:
    import torch

    if device.type == "cuda":
        torch.cuda.synchronize()


def timed(fn, device, reps: int) -> float:
    """Mean seconds per call over `reps` calls, after one warm-up call."""
    fn()
    sync(device)
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    sync(device)
    return (time.perf_counter() - t0) / reps


def measure(model, forward, infer, device, steps: int) -> tuple[float, float]:
    """(seconds per training step, seconds per inference) of `model`, each the mean of `steps`
    calls after a warm-up: forward(i) is the output of training batch i (its collation
    included), trained as the train loop does (MSE, backward, an SGD step); infer(i) is one
    cloud's output, in eval mode without gradients. Ours and the naive baseline alike."""
    import torch

    opt = torch.optim.SGD(model.parameters(), lr=1e-3, momentum=0.9)
    state = {"i": 0}

    def step():
        out = forward(state["i"])
        state["i"] += 1
        loss = torch.nn.functional.mse_loss(out, torch.zeros_like(out))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    def one():
        with torch.no_grad():
            infer(state["i"])
        state["i"] += 1

    model.train()
    t_step = timed(step, device, steps)
    model.eval()
    return t_step, timed(one, device, steps)


def bench_ours(label, clouds, batch, steps, device) -> dict:
    import torch

    from smnet_cli import structure
    from smnet_cli.models.registry import build_model
    from smnet_cli.specs import resolve_config

    name, override = OURS[label]
    info = {
        "device_spec": None,
        "preprocess": {},
        "rest_points": None,
        "n_points": len(clouds[0]),
        "fixed_node_order": False,
        "n_actuators": A,
    }
    cfg = structure.prepare_config(name, resolve_config(name, override), info)
    t0 = time.perf_counter()
    items = [structure.compute(name, cfg, c) for c in clouds]
    t_struct = (time.perf_counter() - t0) / len(clouds)
    torch.manual_seed(0)
    model = build_model(name, cfg, A).to(device)
    names = list(model.input_names)

    def tensors(group):
        b = structure.collate(name, group)
        return {n: torch.as_tensor(b[n]).to(device) for n in names}

    def forward(i):  # a training batch, collated as the train loop does
        s = i % (len(items) // batch)
        return model(**tensors(items[s * batch : (s + 1) * batch]))

    one = [tensors(items[i : i + 1]) for i in range(min(len(items), steps + 1))]
    t_step, t_inf = measure(model, forward, lambda i: model(**one[i % len(one)]), device, steps)
    return {
        "model": label,
        "params": sum(p.numel() for p in model.parameters()),
        "structure_ms": 1e3 * t_struct,
        "train_samples_s": batch / t_step,
        "infer_ms": 1e3 * t_inf,
        "infer_total_ms": 1e3 * (t_inf + t_struct),
    }


def bench_naive(label, clouds, batch, steps, device) -> dict:
    import torch
    from naive_pointnet2 import NaivePointNet2

    torch.manual_seed(0)
    model = NaivePointNet2(A, **NAIVE[label]).to(device)
    xs = [
        torch.as_tensor(np.stack(clouds[i : i + batch])).to(device)
        for i in range(0, len(clouds) - batch + 1, batch)
    ]
    one = [torch.as_tensor(c[None]).to(device) for c in clouds[: steps + 1]]
    t_step, t_inf = measure(
        model, lambda i: model(xs[i % len(xs)]), lambda i: model(one[i % len(one)]), device, steps
    )
    return {
        "model": f"naive {label}",
        "params": sum(p.numel() for p in model.parameters()),
        "structure_ms": 0.0,
        "train_samples_s": batch / t_step,
        "infer_ms": 1e3 * t_inf,
        "infer_total_ms": 1e3 * t_inf,
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=list(OURS), choices=list(OURS))
    ap.add_argument("--points", type=int, default=5048)
    ap.add_argument("--batch-size", type=int, default=2)
    ap.add_argument("--steps", type=int, default=2, help="timed steps after one warm-up")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    clouds = cube_clouds(args.batch_size * (args.steps + 1), args.points)
    rows = []
    for label in args.models:
        rows.append(bench_ours(label, clouds, args.batch_size, args.steps, device))
        print(f"  {label} done", file=sys.stderr, flush=True)
        if label in NAIVE:
            rows.append(bench_naive(label, clouds, args.batch_size, args.steps, device))
            print(f"  naive {label} done", file=sys.stderr, flush=True)
    by = {r["model"]: r for r in rows}
    ratios = {}
    for label in NAIVE:
        if label in by and f"naive {label}" in by:
            ours, naive = by[label], by[f"naive {label}"]
            ratios[label] = {
                "train": ours["train_samples_s"] / naive["train_samples_s"],
                "infer": naive["infer_ms"] / ours["infer_ms"],
                "infer_with_structure": naive["infer_total_ms"] / ours["infer_total_ms"],
            }
    extra = {}
    if device.type == "cuda" and "smnet" in by:
        extra["smnet_epoch_s_20000"] = 20000 / by["smnet"]["train_samples_s"]
        extra["paper_epoch_s"] = PAPER_EPOCH_S
        extra["gpu"] = torch.cuda.get_device_name(device)
    if args.json:
        print(json.dumps({"args": vars(args), "rows": rows, "ratios": ratios, **extra}, indent=2))
        return
    print(
        f"N = {args.points}, batch {args.batch_size}, {args.steps} timed steps, "
        f"device {args.device}, {args.threads} thread(s), {A} outputs"
    )
    print(
        f"{'model':<20} {'params':>10} {'struct ms':>10} {'train smp/s':>12} "
        f"{'infer ms':>10} {'+struct ms':>11}"
    )
    for r in rows:
        print(
            f"{r['model']:<20} {r['params'] / 1e6:>9.2f}M {r['structure_ms']:>10.1f} "
            f"{r['train_samples_s']:>12.2f} {r['infer_ms']:>10.1f} {r['infer_total_ms']:>11.1f}"
        )
    for label, q in ratios.items():
        print(
            f"{label}: precomputed structure vs naive in-forward sampling: training "
            f"{q['train']:.1f}x faster per sample, inference {q['infer']:.1f}x "
            f"({q['infer_with_structure']:.1f}x counting the numpy structure)"
        )
    if extra:
        print(
            f"smnet epoch of 20,000 samples on {extra['gpu']}: {extra['smnet_epoch_s_20000']:.0f} s "
            f"(paper: ~{PAPER_EPOCH_S:.0f} s on an RTX 3090)"
        )


if __name__ == "__main__":
    main()
