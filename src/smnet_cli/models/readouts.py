"""SMNet's read-out with `readout=anchors`: one token per actuator instead of one mean per cloud.

The paper reads the commands from the mean of the per-point features over the cloud. For that
mean to say which of 152 actuators moved, the features must depend on where a point is, and
SMNet's mostly see relative positions (CHANGELOG.md, 0.1.0). Here the token
of actuator a pools the features of the K points nearest its anchor (`an_idx`, structure/
pointnet2.py), so where a feature comes from is given rather than learned:

    token_a  = LayerNorm(Linear([max_k, mean_k] y[an_idx[a]]))  + PosMLP([p_a, n_a])
    command_a = MLP(token_a)                                      one MLP shared by all actuators
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


class AnchorReadout(nn.Module):
    def __init__(self, cin: int, anchors: np.ndarray, normals: np.ndarray, hidden: list[int]):
        super().__init__()
        width = int(hidden[0]) if hidden else cin
        pose = np.concatenate([anchors, normals], axis=1).astype(np.float32)  # (A, 6)
        self.register_buffer("pose", torch.from_numpy(pose))
        self.pool = nn.Linear(2 * cin, width)  # [max, mean] -> token
        self.pool_norm = nn.LayerNorm(width)  # tokens at one scale before the position is added
        self.pos = nn.Sequential(nn.Linear(6, width), nn.ReLU(), nn.Linear(width, width))
        layers: list[nn.Module] = []
        for h in hidden[1:]:
            layers += [nn.Linear(width, int(h)), nn.ReLU()]
            width = int(h)
        self.head = nn.Sequential(*layers, nn.Linear(width, 1))

    def forward(self, y: torch.Tensor, an_idx: torch.Tensor) -> torch.Tensor:
        a = self.pose.shape[0]
        g = y[an_idx]  # (B*A, K, C) features of each actuator's nearest points
        tok = torch.cat([g.max(dim=1).values, g.mean(dim=1)], dim=1)  # (B*A, 2C)
        tok = self.pool_norm(self.pool(tok)).reshape(-1, a, self.pool.out_features)  # (B, A, W)
        tok = tok + self.pos(self.pose)[None]  # (B, A, W)
        return self.head(tok).squeeze(-1)  # (B, A)
