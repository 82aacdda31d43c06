"""Which way round a target is: the device's symmetries, tried against the scan.

A clay model has no marked faces, so the face a user calls "top" may be any of the device's: the
cube has 24 proper rotations onto itself (the permutations of the axes with signs, determinant
+1), a plate 8 (its square's 4 turns about z, each also flipped over). `symmetries(kind)` lists
them; `describe(R)` names one ("x->+y y->-x z->+z": where each device axis goes in the scan).
"""

from __future__ import annotations

import itertools

import numpy as np


def symmetries(kind: str) -> np.ndarray:
    """(K, 3, 3) rotations mapping the device onto itself: 24 for a cube, 8 for a plate.

    The identity comes first, so a tie keeps the scan as it was given."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            r = np.zeros((3, 3))
            r[np.arange(3), perm] = signs
            if np.linalg.det(r) > 0 and (kind != "plate" or abs(r[2, 2]) == 1):
                out.append(r)
    out.sort(key=lambda r: -np.trace(r))  # the identity (trace 3) first
    return np.array(out)


def describe(r: np.ndarray) -> str:
    """Where each device axis goes: 'x->+y y->-x z->+z'."""
    names = "xyz"
    parts = []
    for i in range(3):
        j = int(np.argmax(np.abs(r[:, i])))
        parts.append(f"{names[i]}->{'+' if r[j, i] > 0 else '-'}{names[j]}")
    return " ".join(parts)


def rotate(points: np.ndarray, r: np.ndarray) -> np.ndarray:
    """points (n, 3) turned by r about their centroid (the scan into the device's frame)."""
    c = points.mean(axis=0)
    return (points - c) @ r + c  # row vectors: p @ r applies r^T, the scan -> device direction
