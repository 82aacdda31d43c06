"""What the commands will do: the forward model's shape, compared with the scan it came from.

For a device with a forward model (`solver.bases.load_forward`, or a lab's `--forward FILE.npz`), the
predicted commands give the surface the device will take. That surface is mapped into the
canonical frame of the training set and prepared exactly like the scan (`preprocess.prepare_scan`
with the same record and seed), so both clouds sit in the same normalised frame and have the same
density; then the paper's metrics (Methods): Chamfer, std of the nearest-neighbour distances,
Hausdorff, and the surface complexity of both (Extended Data Table 5).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from smnet_cli.errors import InputError
from smnet_cli.log import detail
from smnet_cli.runtime.metadata import ModelMeta
from smnet_cli.runtime.scan import PreparedScan


def load_forward_for(meta: ModelMeta, forward: str | None = None):
    """The forward model for the model's device (or `forward`: a .npz or a device name)."""
    from smnet_cli.solver.bases import checking_forward, load_forward

    if forward is not None:
        fm = load_forward(forward)
    else:
        fm, note = checking_forward(meta.device())
        if note:  # a statement of method (thermal-nl through thermal's basis), not a fault:
            detail(note)  # every thermal run would repeat it (docs/invert.md says it once)
    if fm.n_actuators != meta.n_actuators:
        raise InputError(
            f"forward model has {fm.n_actuators} actuators, the ONNX model {meta.n_actuators}",
            forward,
            hint="use the forward model of the device the model was trained for",
        )
    return fm


def reproduced_cloud(fm, commands: np.ndarray, meta: ModelMeta, seed: int = 0) -> np.ndarray:
    """The device's shape at `commands` (A,), in the model's normalised frame: (N, 3) float32."""
    from smnet_cli.geometry.frame import apply_frame
    from smnet_cli.preprocess.cloud import prepare_scan

    shape = fm.shape(np.asarray(commands, dtype=np.float64))  # (n_nodes, 3) device rest frame
    frame = meta.preprocess.get("frame")
    canonical = apply_frame(shape, frame) if frame else shape
    return prepare_scan(canonical, meta.preprocess, seed=seed)


def compare(prep: PreparedScan, reproduced: np.ndarray, kind: str) -> dict[str, Any]:
    """Metrics of the reproduced cloud against the prepared scan, and both complexities."""
    from smnet_cli.geometry.complexity import shape_complexity
    from smnet_cli.geometry.metrics import compare_clouds

    m = compare_clouds(prep.points, reproduced)
    out: dict[str, Any] = {k: m[k] for k in ("chamfer", "std_ab", "hausdorff")}
    for key, cloud in (("complexity_scan", prep.points), ("complexity_reproduced", reproduced)):
        try:
            out[key] = float(shape_complexity(cloud, kind)["complexity"])
        except ValueError:  # a face with too few points: not a failure of the inversion
            out[key] = None
    return out
