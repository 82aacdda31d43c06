"""What a network's input can tell: the best answers that reading it through the device's model gives.

Issue 13, item 2 asks why the ionic3d network stops near R2 0.83 on fresh shapes. Its forward
model is linear, so two solvers bound what any network can recover from its input, with no
training:

1. The one-shot inverse: a ridge least-squares solve against the basis in the network's frame
   (centroid and largest norm, linearised: `refine.cloud_transform_jacobian`) of each surface
   node's displacement along its rest normal, c = (Jn Jn^T + lam I)^-1 Jn d, from the exact nodal
   displacements and from N of the surface nodes (each node's displacement then a
   Gaussian-weighted plane fit to the points near it). The cube's edge nodes are left out (within
   `--edge-band` of two faces' planes: there the normal is ambiguous and a node's neighbours span
   two faces; 97% of the estimate's error sat there).
2. The closed loop (`ClosedLoop.run`, from zero commands) against the cloud prepared as the
   shipped model's record prepares it (voxel averaging, N points, per-cloud frame), and against
   the same with the `--variants` N and voxel sizes (default: ionic3d's old record, 1,536 points
   at 0.0175, and finer ones): how much of the shape each preprocessing keeps.

R2 (each actuator's, averaged) over uniform commands (seed 99, as `bench/fresh_shapes.py`), one
thread.

    python bench/input_ceiling.py [--mech ionic3d] [-n 100] [--loop-shapes 30]
    python bench/input_ceiling.py --mech pneumatic --variants 2048:0.01443 2730:0.01443 4096:0.00722
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from smnet_cli.evaluation.metrics import r2  # uniform average over actuators, as smnet eval

REPO = Path(__file__).resolve().parents[1]


def plane_height(cloud, nodes, normals, sigma, k=24):
    """Per node (M,): the height along its normal of a weighted plane fit to the cloud near it."""
    _, idx = cKDTree(cloud).query(nodes, k=k)
    q = cloud[idx] - nodes[:, None]  # (M, k, 3)
    ref = np.where(np.abs(normals[:, :1]) < 0.9, [1.0, 0, 0], [0, 1.0, 0])
    t1 = ref - (ref * normals).sum(1, keepdims=True) * normals
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(normals, t1)
    h = np.einsum("mkc,mc->mk", q, normals)
    u, v = np.einsum("mkc,mc->mk", q, t1), np.einsum("mkc,mc->mk", q, t2)
    w = np.sqrt(np.exp(-0.5 * (u * u + v * v) / sigma**2))  # (M, k) root weights
    x = np.stack([np.ones_like(u), u, v], -1) * w[..., None]  # (M, k, 3) plane a + b u + c v
    xtx = np.einsum("mkp,mkq->mpq", x, x) + 1e-9 * np.eye(3)
    return np.linalg.solve(xtx, np.einsum("mkp,mk->mp", x, h * w)[..., None])[:, 0, 0]


def main(argv=None) -> int:
    from smnet_cli.geometry.scanner import surface_normals
    from smnet_cli.preprocess.cloud import cloud_transform
    from smnet_cli.solver.bases import load_forward
    from smnet_cli.solver.refine import cloud_transform_jacobian, sphere_frame

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mech", default="ionic3d")
    ap.add_argument("-n", type=int, default=100)
    ap.add_argument("--points", type=int, default=1536, help="the network's N")
    ap.add_argument("--seed", type=int, default=99)
    ap.add_argument("--edge-band", type=float, default=0.03, help="normalised units")
    ap.add_argument("--loop-shapes", type=int, default=30, help="shapes for the loop's table")
    ap.add_argument(
        "--variants",
        nargs="+",
        default=["1536:0.0175", "1536:0.00875", "2048:0.00875", "3072:0.004375"],
        help="POINTS:VOXEL records for the loop's table, after the shipped model's own",
    )
    args = ap.parse_args(argv)
    fm = load_forward(args.mech)
    rest, basis = fm.rest.astype(np.float64), fm.basis.astype(np.float64)  # (M, 3), (A, M, 3)
    mu, s = sphere_frame(rest)
    y0 = (rest - mu) / s
    d_mu, d_s = cloud_transform_jacobian(rest, basis)
    jac = (basis - d_mu[:, None, :]) / s - d_s[:, None, None] * y0[None] / s  # (A, M, 3)
    normals = surface_normals(rest, "cube")
    # off the cube's edges: within `band` of two faces' planes a node's neighbours span both faces
    keep = (np.abs(y0) > np.abs(y0).max() - args.edge_band).sum(1) < 2
    jn = np.einsum("amc,mc->am", jac, normals)[:, keep]  # (A, M') frame-linearised normal rows
    gram = jn @ jn.T
    print(f"{args.mech}: {len(basis)} commands, {keep.sum()} of {len(rest)} nodes off the edges, "
          f"cond(Jn Jn^T) {np.linalg.cond(gram):.3g}")  # fmt: skip
    rng = np.random.default_rng(args.seed)
    truth = rng.uniform(-1.0, 1.0, (args.n, len(basis)))
    exact, cloud = [], []
    for c in truth:
        y = rest + np.einsum("a,amc->mc", c, basis)  # (M, 3) the deformed surface nodes
        yn = (y - sphere_frame(y)[0]) / sphere_frame(y)[1]
        exact.append(np.einsum("mc,mc->m", yn - y0, normals)[keep])
        pts = y[rng.choice(len(y), min(args.points, len(y)), replace=False)]
        centre, scale = cloud_transform(pts, "sphere")
        cloud.append(plane_height((pts - centre) / scale, y0[keep], normals[keep], 0.03))
    print(f"{'ridge lam':>10} {'exact nodal R2':>15} {'from N points R2':>17}")
    for lam in (1e-6, 1e-4, 1e-3, 1e-2, 3e-2):
        inv = np.linalg.solve(gram + lam * np.trace(gram) / len(gram) * np.eye(len(gram)), jn)
        rows = [np.clip(np.asarray(d) @ inv.T, -1.0, 1.0) for d in (exact, cloud)]
        print(f"{lam:>10.0e} {r2(truth, rows[0]):>15.3f} {r2(truth, rows[1]):>17.3f}")
    variants = [tuple(float(x) for x in v.split(":")) for v in args.variants]
    loop_table(args.mech, fm, truth[: args.loop_shapes], variants)
    return 0


def loop_table(mech: str, fm, truth: np.ndarray, variants: list[tuple[float, float]]) -> None:
    """The closed loop against prepared clouds: the shipped record, then each (points, voxel)."""
    from smnet_cli.preprocess.cloud import prepare_scan
    from smnet_cli.runtime import load_model
    from smnet_cli.solver.closed_loop import ClosedLoop

    meta = load_model(REPO / "src/smnet_cli/assets/models" / f"{mech}.onnx", threads=1).meta
    base = dict(meta.preprocess)
    n0, v0 = int(base["points"]), float(base["voxel"])
    rows = [(n0, v0)] + [(int(n), v) for n, v in variants]
    print(f"closed loop from zero against the prepared cloud, {len(truth)} shapes")
    print(f"{'points':>7} {'voxel':>8} {'R2':>7}")
    for k, (n, vox) in enumerate(rows):
        record = {**base, "points": n, "voxel": vox}
        loop = ClosedLoop(fm, record, meta.command_range)
        answers = [
            loop.run(prepare_scan(fm.shape(c).astype(np.float64), record, seed=0), None).commands
            for c in truth
        ]
        tag = "  (the shipped model's record)" if k == 0 else ""
        print(f"{n:>7} {vox:>8.5f} {r2(truth, np.array(answers)):>7.3f}{tag}", flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
