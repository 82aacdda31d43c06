"""A tiny binary PLY writer for point clouds (what `smnet reproduce` writes).

Binary little-endian, `float x, y, z` per vertex (float64 with `double=True`), no faces; written
atomically. Reading PLY (and other scan formats) lives in `io/scans.py`.
"""

from __future__ import annotations

import os

import numpy as np

from .. import __version__
from ..atomic import atomic_open


def ply_bytes(points: np.ndarray, double: bool = False, comment: str | None = None) -> bytes:
    """The whole PLY file for points (n, 3) as bytes."""
    pts = np.asarray(points, dtype="<f8" if double else "<f4").reshape(-1, 3)  # (n, 3)
    kind = "double" if double else "float"
    lines = ["ply", "format binary_little_endian 1.0", f"comment written by smnet {__version__}"]
    if comment:
        lines += [f"comment {c}" for c in comment.splitlines()]
    lines += [f"element vertex {len(pts)}", *(f"property {kind} {a}" for a in "xyz"), "end_header"]
    return ("\n".join(lines) + "\n").encode("ascii") + np.ascontiguousarray(pts).tobytes()


def write_ply(
    path: str | os.PathLike,
    points: np.ndarray,
    force: bool = False,
    double: bool = False,
    comment: str | None = None,
) -> None:
    """Write points (n, 3) to `path` atomically (never clobbering without `force`)."""
    data = ply_bytes(points, double, comment)
    with atomic_open(path, "wb", force=force) as f:
        f.write(data)
