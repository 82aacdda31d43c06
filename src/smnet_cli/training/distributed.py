"""DistributedDataParallel under `torchrun`, and the single-process case with the same code path.

`torchrun --nproc-per-node N smnet train ...` sets RANK/WORLD_SIZE/LOCAL_RANK; `setup()` then
starts a process group (NCCL when training on CUDA, gloo on CPU) and each rank takes its slice of
every epoch through a `DistributedSampler`. Without torchrun the world is one process and nothing
is initialised. Only rank 0 logs and writes files (`is_main`).

`--batch-size` is per process: the effective batch is batch size x world size, and DDP's gradient
average over ranks makes N processes with batch b step exactly like one process with batch N*b
(for models without batch statistics; BatchNorm normalises per rank).
"""

from __future__ import annotations

import datetime
import os
from dataclasses import dataclass

import numpy as np
import torch
import torch.distributed as tdist


@dataclass
class Dist:
    rank: int = 0
    world: int = 1
    local_rank: int = 0
    backend: str | None = None

    @property
    def enabled(self) -> bool:
        return self.world > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def from_env() -> Dist:
    """What torchrun (or any launcher setting RANK/WORLD_SIZE) says about this process."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Dist()
    return Dist(
        rank=int(os.environ.get("RANK", "0")),
        world=world,
        local_rank=int(os.environ.get("LOCAL_RANK", "0")),
    )


def setup(device_type: str) -> Dist:
    """Initialise the process group when launched by torchrun; a no-op in a single process.

    The timeout is long because rank 0 may spend a while building the structure cache while the
    others wait.
    """
    d = from_env()
    if not d.enabled:
        return d
    d.backend = "nccl" if device_type == "cuda" else "gloo"
    if device_type == "cuda":
        torch.cuda.set_device(d.local_rank)  # NCCL collectives (barrier) then use this GPU
    if not tdist.is_initialized():
        tdist.init_process_group(backend=d.backend, timeout=datetime.timedelta(hours=2))
    return d


def cleanup(d: Dist) -> None:
    if d.enabled and tdist.is_initialized():
        tdist.destroy_process_group()


def barrier(d: Dist) -> None:
    if d.enabled:
        tdist.barrier()


def all_reduce_sum(d: Dist, values: np.ndarray, device) -> np.ndarray:
    """Sum a float vector over ranks, in float64 (R2 needs sum(y^2) - sum(y)^2 / n exactly)."""
    if not d.enabled:
        return values
    t = torch.as_tensor(values, dtype=torch.float64, device=device)
    tdist.all_reduce(t, op=tdist.ReduceOp.SUM)
    return t.cpu().numpy()


def broadcast_array(d: Dist, values: np.ndarray, device) -> np.ndarray:
    """Rank 0's float vector on every rank (decisions taken by rank 0's clock)."""
    if not d.enabled:
        return values
    t = torch.as_tensor(values, dtype=torch.float64, device=device)
    tdist.broadcast(t, src=0)
    return t.cpu().numpy()


def wrap(d: Dist, model, device):
    """DDP-wrap the model when distributed (device_ids only on CUDA)."""
    if not d.enabled:
        return model
    from torch.nn.parallel import DistributedDataParallel as DDP

    if device.type == "cuda":
        return DDP(model, device_ids=[device.index])
    return DDP(model)


def broadcast_str(d: Dist, value: str | None) -> str:
    """Rank 0's string on every rank (e.g. the run folder it claimed)."""
    if not d.enabled:
        return value or ""
    box = [value if d.is_main else None]
    tdist.broadcast_object_list(box, src=0)
    return box[0]


def unwrap(model):
    return getattr(model, "module", model)


def sampler(d: Dist, n: int, seed: int, shuffle: bool = True):
    """A DistributedSampler for rank/world (world 1 without torchrun): the shuffle is a function of
    (seed, epoch) only, which makes --resume continue with exactly the order it would have had."""
    from torch.utils.data import DistributedSampler

    return DistributedSampler(
        _Length(n), num_replicas=d.world, rank=d.rank, shuffle=shuffle, seed=seed, drop_last=False
    )


class _Length:
    """DistributedSampler only needs len(dataset)."""

    def __init__(self, n: int):
        self.n = n

    def __len__(self) -> int:
        return self.n
