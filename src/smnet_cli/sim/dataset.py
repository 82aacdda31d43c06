"""Simulated trials as a raw dataset: what `smnet simulate` and `smnet reproduce -o x.h5` write.

Nodes are the device's surface in its own order (labels 1..n, one instance named after the
device); trials are written as the simulator yields them, so a 20,000-trial run never sits in
memory, and the file appears only when every trial is in (the writer is atomic).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from smnet_cli.io.datasets.raw import RawDatasetWriter, RawMeta, compress_trial
from smnet_cli.log import progress
from smnet_cli.sim.simulator import Simulator


def device_meta(dev, extra: dict[str, Any]) -> RawMeta:
    """The raw-dataset description of a built-in device's surface nodes (labels 1..n)."""
    return RawMeta(
        device=dev.name,
        n_actuators=dev.n_actuators,
        command_range=dev.command_range,
        device_spec=dev.to_dict(),
        surface_only=True,
        fixed_node_order=True,
        extra=extra,
    )


def write_simulated(
    path: str | os.PathLike,
    sim: Simulator,
    commands: np.ndarray,
    ids: Sequence[str],
    extra: dict[str, Any],
    *,
    force: bool = False,
    compression: str | None = "gzip",
    on_block: Callable[[int, np.ndarray], None] | None = None,
    before_commit: Callable[[], None] | None = None,
) -> None:
    """Simulate `commands` (n, A) and write them with their displacements to `path`.

    `extra` goes into the dataset's free JSON (generator, seed, ...; the simulator's rescaled
    trials are added); `on_block(start, displacements (b, n, 3))` sees every block once it is
    written (extra exports, statistics), and `before_commit()` runs last, before the file appears.
    """
    dev = sim.device
    meta = device_meta(dev, extra)
    labels = np.arange(1, sim.n_nodes + 1)
    with (
        RawDatasetWriter(
            path, sim.rest, [dev.name] * sim.n_nodes, labels, len(ids), meta, force, compression
        ) as w,
        progress(f"Simulating {dev.name}", len(ids)) as advance,
    ):
        for s, d in sim.blocks(commands):
            if compression == "gzip":  # zlib level 1 (RLE) per trial: ~2x faster than h5py's gzip 4
                for j, dj in enumerate(d):
                    w.write_chunk(s + j, compress_trial(dj), commands[s + j], ids[s + j])
            else:
                w.write(s, d, commands[s : s + len(d)], ids[s : s + len(d)])
            if on_block is not None:
                on_block(s, d)
            advance(len(d))
        if before_commit is not None:
            before_commit()
        if "rescaled_trials" in sim.stats:  # trial index within this run -> factor applied
            w.update_extra({"rescaled_trials": sim.stats["rescaled_trials"]})
