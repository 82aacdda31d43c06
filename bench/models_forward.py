"""Forward (and one training step) time per cloud for SMNet, its presets and the KPConv/PointNet++
baselines, at N = 5048 points, in eager PyTorch; the full `smnet` is the side-by-side baseline.

    python bench/models_forward.py                          # all models, 1 thread, CPU
    python bench/models_forward.py --models smnet-s smnet-xs --batch 4 --threads 2
    python bench/models_forward.py --device cuda --batch 8  # on a GPU

Prints one row per model: parameters, numpy structure time per cloud (computed once, cached in
training), eval forward and train step (forward + backward + SGD) per cloud as wall time and
process CPU time, and the ratio of the eval CPU time to the full smnet's. Figures from a shared
CPU are noisy: compare rows of one run, and prefer the CPU times.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def cube_cloud(n: int, rng: np.random.Generator) -> np.ndarray:
    """Random points on the surface of a cube, scaled to max norm 1: (n, 3) float32."""
    p = rng.uniform(-1, 1, (n, 3))
    p[np.arange(n), rng.integers(0, 3, n)] = rng.choice([-1.0, 1.0], n)
    return (p / np.linalg.norm(p, axis=1).max()).astype(np.float32)


def best_of(fn, reps: int) -> tuple[float, float]:
    """Shortest wall and process-CPU time of `reps` calls (after one warm-up), in seconds.

    On a shared machine the CPU time is the steadier figure (it does not count the time other
    jobs held the core); with one thread it is the work done.
    """
    fn()
    wall, cpu = [], []
    for _ in range(reps):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return min(wall), min(cpu)


def bench_model(
    name: str, n_points: int, batch: int, reps: int, device: str, n_actuators: int, train: bool
) -> dict:
    import torch

    from smnet_cli import structure
    from smnet_cli.models.registry import build_model
    from smnet_cli.specs import resolve_config

    cfg = resolve_config(name)
    rng = np.random.default_rng(0)
    clouds = [cube_cloud(n_points, rng) for _ in range(batch)]
    structure.compute(name, cfg, cube_cloud(n_points, rng))  # warm-up (imports, caches)
    t0 = time.perf_counter()
    items = [structure.compute(name, cfg, c) for c in clouds]
    t_struct = (time.perf_counter() - t0) / batch
    feed = {k: torch.from_numpy(v).to(device) for k, v in structure.collate(name, items).items()}
    model = build_model(name, cfg, n_actuators).to(device)
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)

    def forward():
        with torch.inference_mode():
            model(**feed)
        sync()

    model.eval()
    t_eval, c_eval = (t / batch for t in best_of(forward, reps))
    t_train = c_train = float("nan")
    if train:
        model.train()
        opt = torch.optim.SGD(model.parameters(), lr=0.1, momentum=0.9)
        target = torch.zeros(batch, n_actuators, device=device)

        def step():
            opt.zero_grad()
            torch.nn.functional.mse_loss(model(**feed), target).backward()
            opt.step()
            sync()

        t_train, c_train = (t / batch for t in best_of(step, max(1, reps - 1)))
    return {
        "model": name,
        "params": sum(p.numel() for p in model.parameters()),
        "structure_ms": 1e3 * t_struct,
        "eval_ms": 1e3 * t_eval,
        "eval_cpu_ms": 1e3 * c_eval,
        "train_ms": 1e3 * t_train,
        "train_cpu_ms": 1e3 * c_train,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--models", nargs="+", default=["smnet", "smnet-s", "smnet-xs", "kpconv", "pointnet2"]
    )
    ap.add_argument("--n", type=int, default=5048, help="points per cloud")
    ap.add_argument("--batch", type=int, default=2, help="clouds per forward pass")
    ap.add_argument("--reps", type=int, default=3, help="timed repetitions (best is kept)")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    ap.add_argument("--device", default="cpu", help="cpu or cuda")
    ap.add_argument("--actuators", type=int, default=216, help="outputs (216: ionic3d)")
    ap.add_argument("--no-train", action="store_true", help="skip the training-step timing")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rows = [
        bench_model(
            m, args.n, args.batch, args.reps, args.device, args.actuators, not args.no_train
        )
        for m in args.models
    ]
    base = next((r["eval_cpu_ms"] for r in rows if r["model"] == "smnet"), rows[0]["eval_cpu_ms"])
    where = f"{args.device}, {args.threads} thread(s)" if args.device == "cpu" else args.device
    print(f"N = {args.n}, batch {args.batch}, {where}, torch {torch.__version__}")
    print("ms per cloud: wall (process CPU)")
    print(
        f"{'model':<10} {'params':>11} {'structure':>10} {'eval':>17} {'train step':>18} "
        f"{'eval vs smnet':>14}"
    )
    for r in rows:
        print(
            f"{r['model']:<10} {r['params']:>11,} {r['structure_ms']:>10.1f} "
            f"{r['eval_ms']:>8.1f} ({r['eval_cpu_ms']:>6.1f}) "
            f"{r['train_ms']:>8.1f} ({r['train_cpu_ms']:>7.1f}) "
            f"{r['eval_cpu_ms'] / base:>13.2f}x"
        )


if __name__ == "__main__":
    main()
