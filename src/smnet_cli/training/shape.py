"""Training against the shape: how close the device comes to each target, as a loss.

    obj = ShapeObjective.for_data(data, forward=None, device=torch.device("cpu"))
    ratio = obj(pred_commands, points, centre, scale)   # (B,), differentiable in the commands

For each sample the predicted commands go through the device's forward model (`TorchForward`: the
shipped basis, a `fit-forward` surrogate given as `--forward`, or for a per-sample FEA variant
its base's linear basis), into the training set's canonical frame (the preprocessing record's
R, t), onto the voxel means preprocessing would make of it, and into the sample's own
normalisation (its stored centre and scale). The loss is the mean squared distance from each of
the sample's points to that surface, divided by the same for the rest shape: 1.0 = no better than
the rest shape, 0 = every target point on the device's surface. Directed (target to device), so a
scan with a face missing asks nothing of that face, and labels are not needed: `smnet targets`
sets (no commands) train on it as well as simulated trials. It is a proxy, chosen because it is
well conditioned at a few hundred points (on 512-point pneumatic trials the true commands score
0.01-0.02 and plain gradient descent from zero finds commands correlated 0.9 with them); the judged
figure stays `bench/real_scans.py`'s symmetric Chamfer ratio.
"""

from __future__ import annotations

import numpy as np
import torch

from smnet_cli.errors import InputError, UsageError
from smnet_cli.log import warn
from smnet_cli.solver.torch.forward import TorchForward, VoxelMeans, nearest_sq

LOSSES = ("commands", "shape", "both")
POINTS = 512  # target points per sample the loss reads: the (B, N, V) search is its cost


class ShapeObjective(torch.nn.Module):
    def __init__(self, fwd: TorchForward, frame: dict, rest_transform: dict, voxel: float | None):
        super().__init__()
        self.fwd = fwd
        self.register_buffer("R", torch.as_tensor(np.asarray(frame["R"]), dtype=torch.float32))
        self.register_buffer("t", torch.as_tensor(np.asarray(frame["t"]), dtype=torch.float32))
        with torch.no_grad():
            rest = self._canonical(torch.zeros(1, fwd.n_actuators))[0].double().numpy()  # (n, 3)
        c, s = np.asarray(rest_transform["centre"]), float(rest_transform["scale"])
        self.voxels = VoxelMeans((rest - c) / s, voxel)

    @classmethod
    def for_data(cls, data, forward: str | None, device: torch.device) -> ShapeObjective:
        """The objective of a training set (`structure.batches.TrainData`)."""
        from smnet_cli.geometry.surface import surface_nodes
        from smnet_cli.solver.bases import checking_forward, load_forward

        rec = data.preprocess
        if "frame" not in rec or "rest_transform" not in rec:
            raise InputError(
                "has no preprocessing frame record", data.path, hint="re-run smnet preprocess"
            )
        try:
            if forward:
                fm = load_forward(forward)
            else:
                fm, note = checking_forward(data.device)
                if note:
                    warn(f"--loss shape: {note}")
        except InputError as err:
            raise UsageError(
                f"--loss shape needs the forward model of {data.device!r}: {err}",
                hint="give one with --forward FILE.npz (smnet fit-forward makes it)",
            ) from None
        if fm.n_actuators != data.n_actuators:
            raise UsageError(
                f"--forward has {fm.n_actuators} actuators, the training set {data.n_actuators}"
            )
        nodes = None
        surf = rec.get("surface") or {}
        if surf.get("n_surface") not in (None, fm.n_nodes):  # a surrogate over every node
            nodes, _ = surface_nodes(fm.rest, surf.get("method", "auto"))
        obj = cls(TorchForward(fm, nodes), rec["frame"], rec["rest_transform"], rec.get("voxel"))
        return obj.to(device)

    def _canonical(self, commands: torch.Tensor) -> torch.Tensor:
        """(B, A) -> (B, n, 3): the device's surface at the commands, in the canonical frame."""
        return self.fwd(commands) @ self.R.T + self.t

    def surface(self, commands, centre, scale) -> torch.Tensor:
        """(B, A), (B, 3), (B,) -> (B, V, 3): voxel means in each sample's normalisation."""
        v = self.voxels(self._canonical(commands))
        return (v - centre[:, None, :].float()) / scale[:, None, None].float()

    def forward(self, commands, points, centre, scale) -> torch.Tensor:
        """(B, A) commands, (B, N, 3) points, (B, 3) centres, (B,) scales -> (B,) ratios.

        At most POINTS of each cloud are read, every k-th: a training set's points are in voxel
        order, so a stride spreads them over the surface (and costs no random numbers)."""
        p = points.float()[:, :: max(1, -(-points.shape[1] // POINTS))]
        with torch.no_grad():
            zero = commands.new_zeros(commands.shape)
            base = nearest_sq(p, self.surface(zero, centre, scale)).clamp_min(1e-12)
        return nearest_sq(p, self.surface(commands, centre, scale)) / base


def check_loss(loss: str, weight: float, targets: str | None) -> None:
    if loss not in LOSSES:
        raise UsageError(f"--loss {loss!r}", hint=f"choose one of {', '.join(LOSSES)}")
    if weight <= 0:
        raise UsageError(f"--shape-weight {weight:g} must be positive")
    if targets and loss == "commands":
        raise UsageError(
            "--targets trains on shapes without command labels: it needs --loss shape or both"
        )


def same_preprocessing(a: dict, b: dict, path) -> None:
    """A targets set must be prepared exactly as the training set (frame, normalisation, N)."""
    keys = ("frame", "normalize", "scale", "points", "voxel")
    diff = [k for k in keys if a.get(k) != b.get(k)]
    if diff:
        raise InputError(
            f"was preprocessed differently from the training set ({', '.join(diff)} differ)",
            path,
            hint="preprocess the targets with the training set's options (same device, --points, "
            "--normalize, --scale)",
        )


class Mixed:
    """Labelled trials and unlabelled targets as one map-style dataset: item j of the second set
    is j - len(first), its index offset by the first set's sample count (so a batch's indices
    say which set each sample came from)."""

    def __init__(self, labelled, targets):
        self.sets, self.offset = (labelled, targets), labelled.data.n_samples

    def __len__(self) -> int:
        return len(self.sets[0]) + len(self.sets[1])

    def __getitem__(self, j: int):
        a, b = self.sets
        if j < len(a):
            return a[j]
        i, struct, target = b[j - len(a)]
        return i + self.offset, struct, target

    def where(self, i: int):
        """(TrainData, its sample index) of a batch index."""
        a, b = self.sets
        return (a.data, i) if i < self.offset else (b.data, i - self.offset)


def clouds(samples, idx) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A batch's input clouds and normalisations: points (B, N, 3), centres (B, 3), scales (B,)."""
    pick = [
        samples.where(int(i)) if isinstance(samples, Mixed) else (samples.data, int(i))
        for i in np.asarray(idx)
    ]
    pts = np.stack([d.points(i) for d, i in pick])
    centre = np.stack([d.centre[i] for d, i in pick])
    scale = np.array([d.scale[i] for d, i in pick])
    return torch.as_tensor(pts), torch.as_tensor(centre), torch.as_tensor(scale)


def batch_loss(o, pred, y, idx, samples, objective) -> torch.Tensor:
    """The training loss of a batch: label MSE, the mean shape ratio, or their weighted sum."""
    if o.loss == "commands":
        return torch.nn.functional.mse_loss(pred, y)
    pts, centre, scale = (t.to(pred.device) for t in clouds(samples, idx))
    loss = o.shape_weight * objective(pred, pts, centre, scale).mean()
    lab = torch.isfinite(y).all(dim=1)  # (B,) unlabelled targets add the shape term only
    if o.loss == "both" and bool(lab.any()):
        loss = loss + torch.nn.functional.mse_loss(pred[lab], y[lab])
    return loss


@torch.no_grad()
def mean_ratio(objective, predictor, samples, batch_size: int, pred=None) -> float:
    """Mean shape ratio of a predictor's answers over `samples` (in order); `pred` (S, A): reuse."""
    from smnet_cli.structure.batches import iter_batches

    total, n, at = 0.0, 0, 0
    dev = objective.R.device
    for idx, batch, _ in iter_batches(samples, predictor.model_name, batch_size):
        if pred is None:
            c = np.asarray(predictor(batch), dtype=np.float32)
        else:
            c, at = np.asarray(pred[at : at + len(idx)], dtype=np.float32), at + len(idx)
        pts, centre, scale = (t.to(dev) for t in clouds(samples, idx))
        r = objective(torch.as_tensor(c, device=dev), pts, centre, scale)
        total, n = total + float(r.sum()), n + len(idx)
    return total / max(n, 1)
