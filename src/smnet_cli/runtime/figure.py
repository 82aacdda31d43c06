"""`smnet invert --plot DIR`: per scan, a PNG of the target, the device's shape at the answer and
the distance from each point of that shape to the target (as the README's figure).

Both clouds are in the model's normalised frame (the prepared scan and the forward model's shape
prepared the same way), so distances are in units of the cloud's size (shown in %).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def target_figure(
    target: np.ndarray,
    reached: np.ndarray,
    path: str | os.PathLike,
    title: str = "",
    force: bool = False,
    scale: float = 100.0,
    unit: str = "% of the size",
    labels: tuple[str, str] = ("target (prepared scan)", "device at the commands"),
) -> Path:
    """Three panels: target (N, 3), reached (M, 3), distance of each reached point to the target
    (times `scale`, in `unit`: 100 and % in the normalised frame; 1e3 and mm in metres)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.spatial import cKDTree

    from smnet_cli.atomic import atomic_path

    err = cKDTree(target).query(reached)[0] * scale  # (M,)
    radius = [np.linalg.norm(p - p.mean(axis=0), axis=1) for p in (target, reached)]
    lo, hi = min(r.min() for r in radius), max(r.max() for r in radius)
    fig = plt.figure(figsize=(13, 4.4))
    panels = [
        (target, radius[0], labels[0], "viridis", (lo, hi)),
        (reached, radius[1], labels[1], "viridis", (lo, hi)),
        (reached, err, "distance to the target", "magma", (0.0, float(np.percentile(err, 99)))),
    ]
    for k, (p, c, name, cmap, (vmin, vmax)) in enumerate(panels):
        ax = fig.add_subplot(1, 3, k + 1, projection="3d")
        sc = ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=c, s=2, cmap=cmap, vmin=vmin, vmax=vmax)
        ax.view_init(elev=25, azim=-60)
        ax.set_box_aspect((1, 1, 1))
        ax.set_axis_off()
        ax.set_title(name)
        if k == 2:
            fig.colorbar(sc, ax=ax, shrink=0.6, label=unit)
    if title:
        fig.suptitle(title)
    fig.subplots_adjust(left=0.0, right=0.95, top=0.88, bottom=0.02, wspace=0.0)
    with atomic_path(path, force) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return Path(path)
