"""Helpers shared by the model tests (imported by test_models_*.py; needs torch)."""

from __future__ import annotations

import numpy as np
import torch


def cloud(n: int, seed: int = 0) -> np.ndarray:
    """Points on a unit-norm cube's surface, (n, 3) float32."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1, 1, (n, 3))
    p[np.arange(n), rng.integers(0, 3, n)] = rng.choice([-1.0, 1.0], n)
    return (p / np.linalg.norm(p, axis=1).max()).astype(np.float32)


def calibrate(model, example: dict[str, torch.Tensor]):
    """BatchNorm statistics from one batch (norm=fixed's too), then eval(): with the untrained
    (0, 1) statistics the signal shrinks to ~1e-5 and every output would be the same (a vacuous
    comparison)."""
    from smnet_cli.models.norms import recompute_batchnorm

    recompute_batchnorm(model, [example])
    return model.eval()


def tensors(batch: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(v) for k, v in batch.items()}
