"""Structures of the baselines that need no neighbourhoods (numpy only).

Three namespaces, named "smnet_cli.structure.simple:<name>" in the model specs (`smnet_cli.specs`):

    points       pointnet        points (N, 3)
    fixed_order  linear, mlp     points (N, 3) in the training set's fixed node order
    voxels       cnn3d           voxels (1, G, G, G): the cloud splatted on a G^3 grid

Every `compute` returns the points too (the loader pads and batches them like any other input).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from smnet_cli.errors import InputError, SmnetError


def _check(points: np.ndarray, name: str) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float32)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise InputError(f"{name}: points must be a non-empty (N, 3) array, got shape {pts.shape}")
    if not np.isfinite(pts).all():
        raise InputError(f"{name}: the cloud has NaN or infinite coordinates")
    return pts


def _pad_repeat(clouds: list[np.ndarray]) -> np.ndarray:
    """(B, N_max, 3): short clouds repeat their last point; a max pool over points ignores repeats."""
    n_max = max(len(c) for c in clouds)
    out = np.empty((len(clouds), n_max, 3), dtype=np.float32)
    for b, c in enumerate(clouds):
        out[b, : len(c)] = c
        out[b, len(c) :] = c[-1]
    return out


class points:  # noqa: N801 - a namespace named like the structure it provides
    """PointNet: the cloud itself."""

    @staticmethod
    def input_names(config: dict[str, Any]) -> list[str]:
        return ["points"]

    @staticmethod
    def compute(config: dict[str, Any], pts: np.ndarray, device_spec: dict | None = None):
        return {"points": _check(pts, "pointnet")}

    @staticmethod
    def collate(items: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        return {"points": _pad_repeat([it["points"] for it in items])}


class fixed_order:  # noqa: N801
    """Linear / MLP on the node displacement vector: point i is the same FEA node in every sample.

    Only training sets whose preprocessing kept a fixed node order (no voxel averaging, one
    subset of nodes for all samples: attrs `fixed_node_order`, dataset `/node_index`) qualify;
    a scan has no node order (`preprocess.prepare_scan` stands in the aligned scan point nearest
    each rest node), so these models are the paper's baselines rather than ones to ship.
    """

    @staticmethod
    def input_names(config: dict[str, Any]) -> list[str]:
        return ["points"]

    @staticmethod
    def check_config(config: dict[str, Any], name: str = "linear/mlp") -> int:
        """The fixed point count, or a clear error when the data have no fixed node order."""
        if not config.get("fixed_node_order") or not config.get("n_points"):
            raise SmnetError(
                f"the {name} model needs a training set with a fixed node order "
                "(attrs fixed_node_order, /node_index), and this one has none",
                hint="make one with smnet preprocess RAW.h5 --fixed-order (the same nodes in "
                "every sample), or choose a point-cloud model such as anchored or pointnet",
            )
        return int(config["n_points"])

    @staticmethod
    def prepare_config(config: dict[str, Any], info: dict[str, Any]) -> dict[str, Any]:
        config["fixed_node_order"] = bool(info.get("fixed_node_order", False))
        config["n_points"] = int(info["n_points"]) if info.get("n_points") else None
        fixed_order.check_config(config)
        return config

    @staticmethod
    def compute(config: dict[str, Any], pts: np.ndarray, device_spec: dict | None = None):
        n = fixed_order.check_config(config)
        pts = _check(pts, "linear/mlp")
        if len(pts) != n:
            raise InputError(
                f"linear/mlp: the cloud has {len(pts)} points, the model takes exactly {n} "
                "fixed-order nodes",
                hint="use clouds from the same preprocessed training set",
            )
        return {"points": pts}

    @staticmethod
    def collate(items: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        return {"points": np.stack([it["points"] for it in items]).astype(np.float32)}


def splat(pts: np.ndarray, grid: int, extent: float) -> np.ndarray:
    """Trilinear splat of the points on a grid x grid x grid lattice over [-extent, extent]^3.

    Each point spreads a unit weight over the 8 voxel centres around it, so the grid moves
    smoothly with sub-voxel displacements (a binary occupancy would not see a 1/3-voxel bulge).
    Points outside the box are clamped onto its border cells. Scaled by grid^2 / N so a surface
    reads O(1) whatever the point count. Returns (grid, grid, grid) float32, index order (x, y, z).
    """
    g = int(grid)
    u = (pts.astype(np.float64) + extent) / (2 * extent) * g - 0.5  # voxel-centre coordinates
    u = np.clip(u, 0.0, g - 1.0)  # (N, 3)
    lo = np.minimum(np.floor(u).astype(np.int64), g - 2)  # (N, 3) lower corner
    f = u - lo  # (N, 3) fractional position in the cell, in [0, 1]
    out = np.zeros(g * g * g, dtype=np.float64)
    for corner in range(8):
        bit = np.array([(corner >> 2) & 1, (corner >> 1) & 1, corner & 1])  # (3,)
        w = np.prod(np.where(bit, f, 1.0 - f), axis=1)  # (N,)
        ijk = lo + bit  # (N, 3)
        lin = (ijk[:, 0] * g + ijk[:, 1]) * g + ijk[:, 2]
        out += np.bincount(lin, weights=w, minlength=g**3)
    return (out * (g * g / len(pts))).reshape(g, g, g).astype(np.float32)


class voxels:  # noqa: N801
    """3D CNN: a splatted occupancy grid of the cloud (the network never sees the points)."""

    @staticmethod
    def input_names(config: dict[str, Any]) -> list[str]:
        return ["voxels"]

    @staticmethod
    def prepare_config(config: dict[str, Any], info: dict[str, Any]) -> dict[str, Any]:
        """`extent` None: fit the box to the rest shape with a 25% margin for the deformation."""
        rest = info.get("rest_points")
        if config.get("extent") is None and rest is not None and len(rest):
            config["extent"] = float(round(1.25 * float(np.abs(rest).max()), 4))
        return config

    @staticmethod
    def compute(config: dict[str, Any], pts: np.ndarray, device_spec: dict | None = None):
        pts = _check(pts, "cnn3d")
        extent = float(config.get("extent") or 1.0)  # unprepared: the unit sphere's bounding box
        grid = splat(pts, int(config["grid"]), extent)[None]  # (1, G, G, G)
        return {"points": pts, "voxels": grid}

    @staticmethod
    def collate(items: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        return {
            "points": _pad_repeat([it["points"] for it in items]),
            "voxels": np.stack([it["voxels"] for it in items]).astype(np.float32),  # (B,1,G,G,G)
        }
