"""Draw the actuator numbering of the built-in devices on the unfolded cube (docs/img/*.png).

    python docs/make_device_figures.py

The net: the four side faces in a strip -y, +x, +y, -x (going round the cube), +z above -y and
-z below it; every face is drawn as seen from outside with its (u, v) axes pointing right and up
(FACE_AXES in smnet_cli/devices/catalog.py), so neighbouring tiles (drawn with a small gap) share their common edge.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from smnet_cli.devices import get_device
from smnet_cli.devices.catalog import EDGE, FACE_AXES, FACE_NORMALS, PITCH, N

OUT = Path(__file__).resolve().parent / "img"
GAP = 0.9
NET = {"-y": (0, 1), "+x": (1, 1), "+y": (2, 1), "-x": (3, 1), "+z": (0, 2), "-z": (0, 0)}


def cell_index(face: str, row: int, col: int) -> tuple[int, int, int]:
    """The grid cell (i, j, k) under pixel (row, col) of a face."""
    u, v, n = (np.array(a) for a in (*FACE_AXES[face], FACE_NORMALS[face]))
    p = n * (EDGE / 2 - PITCH / 2) + u * PITCH * (col - 2.5) + v * PITCH * (row - 2.5)
    return tuple(int(x) for x in np.floor((p + EDGE / 2) / PITCH + 1e-9))


def draw(labels, title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(13, 10))
    for face, (tx, ty) in NET.items():
        x0, y0 = tx * (N + GAP), ty * (N + GAP)  # a gap between tiles leaves room for titles
        ax.add_patch(plt.Rectangle((x0, y0), N, N, fill=False, lw=2))
        u, v = FACE_AXES[face]
        axis = lambda a: ("+" if sum(a) > 0 else "-") + "xyz"[int(np.flatnonzero(a)[0])]  # noqa: E731
        ax.text(
            x0 + N / 2,
            y0 + N + 0.15,
            f"face {face}   (u = {axis(u)} right, v = {axis(v)} up)",
            ha="center",
            va="bottom",
            fontsize=8,
            weight="bold",
        )
        for row in range(N):
            for col in range(N):
                ax.add_patch(plt.Rectangle((x0 + col, y0 + row), 1, 1, fill=False, lw=0.4))
                ax.text(
                    x0 + col + 0.5,
                    y0 + row + 0.5,
                    labels(face, row, col),
                    ha="center",
                    va="center",
                    fontsize=6.5,
                )
    ax.set_xlim(-0.5, 4 * (N + GAP))
    ax.set_ylim(-0.5, 3 * (N + GAP) + 0.5)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(title, fontsize=11)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def main() -> None:
    OUT.mkdir(exist_ok=True)
    cells = {a.ijk: a for a in get_device("thermal").actuators}

    def cell_label(face, row, col):
        a = cells[cell_index(face, row, col)]
        return f"{a.index}\n{a.name}"

    draw(
        cell_label,
        "thermal / pneumatic: actuator index and name c{i}{j}{k} of the surface cell "
        "under each square\n(edge and corner cells appear on 2-3 faces)",
        OUT / "devices_cells_net.png",
    )
    pix = {(a.face, a.row, a.col): a for a in get_device("ionic3d").actuators}
    draw(
        lambda f, r, c: f"{pix[(f, r, c)].index}\nr{r}c{c}",
        "ionic3d: actuator index = face * 36 + row * 6 + col, faces +x, -x, +y, -y, +z, -z "
        "(row along v, col along u)",
        OUT / "devices_ionic3d_net.png",
    )
    print(f"wrote {OUT}/devices_cells_net.png and devices_ionic3d_net.png")


if __name__ == "__main__":
    main()
