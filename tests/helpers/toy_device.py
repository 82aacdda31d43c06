"""A toy linear device for closed-loop tests: a unit sphere whose nodes bulge radially around each
actuator's centre (a Gaussian footprint)."""

from __future__ import annotations

import numpy as np


def toy_device(n: int = 1500, a: int = 24, seed: int = 0):
    """(rest nodes (n, 3), actuator centres (a, 3), basis (a, n, 3))."""
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    cent = rng.normal(size=(a, 3))
    cent /= np.linalg.norm(cent, axis=1, keepdims=True)
    w = np.exp(-((p[None] - cent[:, None]) ** 2).sum(-1) / 0.1)  # (a, n)
    basis = (w[..., None] * p[None]) * 0.05  # (a, n, 3)
    return p, cent, basis
