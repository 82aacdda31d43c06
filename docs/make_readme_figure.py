"""Render docs/img/readme_thermal.png: target scan, reproduction, per-point error (three panels).

    smnet invert examples/scans/thermal_example.ply --mech thermal --refine -o c.csv
    smnet reproduce c.csv --mech thermal -o reproduced.ply
    python docs/make_readme_figure.py examples/scans/thermal_example.ply reproduced.ply

Both clouds at full resolution in the device's frame (metres), so the third panel shows the shape
error rather than the spacing of two subsamples. Colours of the first two panels: distance from
the centre (the bulges); of the third: distance from each reproduced point to the target, in mm.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from smnet_cli.io.scans import read_scan


def main(target: str, reproduced: str, out: str = "docs/img/readme_thermal.png") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a, b = read_scan(target), read_scan(reproduced)
    err, _ = cKDTree(a).query(b)  # (Nb,) distance of each reproduced point to the target
    err = err * 1e3  # mm
    fig = plt.figure(figsize=(13, 4.4))
    panels = [
        (a, np.linalg.norm(a, axis=1), "target scan", "viridis"),
        (b, np.linalg.norm(b, axis=1), "device at the inverted commands", "viridis"),
        (b, err, "distance to the target", "magma"),
    ]
    lo = min(np.linalg.norm(a, axis=1).min(), np.linalg.norm(b, axis=1).min())
    hi = max(np.linalg.norm(a, axis=1).max(), np.linalg.norm(b, axis=1).max())
    for k, (p, c, title, cmap) in enumerate(panels):
        ax = fig.add_subplot(1, 3, k + 1, projection="3d")
        vmin, vmax = (lo, hi) if k < 2 else (0.0, float(np.percentile(err, 99)))
        sc = ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=c, s=2, cmap=cmap, vmin=vmin, vmax=vmax)
        ax.view_init(elev=25, azim=-60)
        ax.set_box_aspect((1, 1, 1))
        ax.set_axis_off()
        ax.set_title(title)
        if k == 2:
            fig.colorbar(sc, ax=ax, shrink=0.6, label="mm")
    fig.subplots_adjust(left=0.0, right=0.95, top=0.9, bottom=0.02, wspace=0.0)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(*sys.argv[1:])
