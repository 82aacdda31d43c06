"""A device's forward model in torch, differentiable, and the geometry of the shape loss.

`TorchForward(fm)` is `solver.forward.ForwardModel` (a shipped linear basis or a `fit-forward`
surrogate with second-order terms) as a module: commands (B, A) -> surface (B, n, 3), float32,
with gradients to the commands. `VoxelMeans` averages the surface the way preprocessing averages
a cloud (one fixed assignment of nodes to voxels, made at rest), and `nearest_sq` is the
directed squared nearest-neighbour distance that the shape loss is made of.
"""

from __future__ import annotations

import numpy as np
import torch

from smnet_cli.geometry.sampling import voxel_mean
from smnet_cli.solver.forward import ForwardModel


class TorchForward(torch.nn.Module):
    """commands (B, A) -> surface (B, n, 3) of a ForwardModel, at the nodes `nodes` (default all)."""

    def __init__(self, fm: ForwardModel, nodes: np.ndarray | None = None):
        super().__init__()
        idx = np.arange(fm.n_nodes) if nodes is None else np.asarray(nodes, dtype=np.int64)
        self.n_actuators, self.n_nodes = fm.n_actuators, len(idx)
        self.register_buffer("rest", torch.as_tensor(fm.rest[idx], dtype=torch.float32))  # (n, 3)
        basis = fm.basis[:, idx].reshape(fm.n_actuators, -1)  # (A, n*3)
        self.register_buffer("basis", torch.as_tensor(basis, dtype=torch.float32))
        self.quadratic = fm.quad is not None
        if self.quadratic:
            quad = fm.quad[:, idx].reshape(len(fm.quad_pairs), -1)  # (P, n*3)
            self.register_buffer("quad", torch.as_tensor(quad, dtype=torch.float32))
            self.register_buffer("pairs", torch.as_tensor(fm.quad_pairs, dtype=torch.long))

    def forward(self, commands: torch.Tensor) -> torch.Tensor:
        c = commands.to(self.basis.dtype)  # (B, A)
        d = c @ self.basis  # (B, n*3)
        if self.quadratic:
            d = (
                d + (c[:, self.pairs[:, 0]] * c[:, self.pairs[:, 1]]) @ self.quad
            )  # (B, P) @ (P, n*3)
        return self.rest + d.view(len(c), self.n_nodes, 3)


class VoxelMeans(torch.nn.Module):
    """(B, n, 3) -> (B, V, 3): the mean of the nodes in each voxel, the voxels fixed at rest.

    Preprocessing averages every cloud on a voxel grid before it draws N points; comparing a
    target's points with the device's nodes directly would measure the mesh's spacing (on a
    512-point pneumatic target it swamps the deformation: the true commands score 0.94 of the
    rest shape), comparing them with the same voxel means measures the shape (0.01-0.02)."""

    def __init__(self, rest_normalised: np.ndarray, voxel: float | None):
        super().__init__()
        q = np.asarray(rest_normalised, dtype=np.float64)
        # the preprocessing's own cell rule (geometry.sampling.voxel_mean), not a copy of it
        inv = voxel_mean(q, voxel, return_inverse=True)[1] if voxel else np.arange(len(q))
        inv = np.asarray(inv, dtype=np.int64).ravel()
        self.n_voxels = int(inv.max()) + 1
        self.register_buffer("inv", torch.as_tensor(inv))  # (n,) voxel of each node
        counts = np.bincount(inv, minlength=self.n_voxels).astype(np.float32)
        self.register_buffer("counts", torch.as_tensor(counts)[None, :, None])  # (1, V, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = x.new_zeros(len(x), self.n_voxels, 3).index_add_(1, self.inv, x)  # (B, V, 3)
        return out / self.counts


def nearest_sq(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(B, n, 3), (B, m, 3) -> (B,): mean over a's points of the squared distance to b's nearest.

    The nearest points are found without a graph, then the distances to them are taken with one:
    the gradient is the same as through `amin` of the (B, n, m) matrix, which passes it to the
    nearest point only, and neither that matrix nor its backward is made. On the CPU the search
    is a k-d tree per cloud (about 5x cheaper than the matrix at n = 512, m = 3,500)."""
    j = _nearest(a.detach(), b.detach())  # (B, n)
    near = torch.gather(b, 1, j[..., None].expand(-1, -1, 3))  # (B, n, 3)
    return (a - near).square().sum(dim=2).mean(dim=1)


def _nearest(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    if a.device.type != "cpu":
        return torch.cdist(a, b).argmin(dim=2)
    from scipy.spatial import cKDTree

    an, bn = a.double().numpy(), b.double().numpy()
    j = np.stack([cKDTree(bn[i]).query(an[i], k=1)[1] for i in range(len(an))])
    return torch.as_tensor(j, dtype=torch.long)
