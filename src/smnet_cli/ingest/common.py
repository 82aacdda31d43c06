"""What both kinds of ingest share: the options, the reference node set, the staged trials, the
device and command checks, and the atomic writing of the raw dataset with its summary.

`ingest.trials` (Abaqus/COMSOL trial files) and `ingest.paper` (the paper's CSV layout) fill a
`Batch` and a `Stage`, then call `write_dataset`.
"""

from __future__ import annotations

import tempfile
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from smnet_cli.errors import InputError, UsageError
from smnet_cli.io.datasets.raw import RawDatasetWriter, RawMeta, current_command_line
from smnet_cli.io.digest import sha256_file
from smnet_cli.io.fea.base import LABEL_BITS
from smnet_cli.options.ingest import IngestOptions  # noqa: F401  re-exported

REST_KEYWORDS = ("auto", "coord-u", "coord", "frame0")
REST_TOL = 1e-4  # relative to the model's size; 6-digit reports agree to ~1e-5


@dataclass
class Reference:
    """The node set every trial must have, and its rest positions (metres)."""

    instances: list[str]
    keys: np.ndarray  # (n,) int64, sorted: instance index << 40 | label
    rest: np.ndarray  # (n, 3)
    source: str
    what: str  # how the rest positions were obtained, in words
    tol: float = 0.0
    footer: bool = False  # its report ends in a footer, so every trial's must

    def __post_init__(self):
        size = max(float(np.abs(self.rest).max()), float(np.linalg.norm(np.ptp(self.rest, 0))))
        self.size = max(size, 1e-30)  # the model's size (m): what tolerances scale with
        self.tol = REST_TOL * self.size

    def name(self, key: int) -> str:
        inst, lab = self.instances[int(key) >> LABEL_BITS], int(key) & ((1 << LABEL_BITS) - 1)
        return f"{inst}.{lab}" if inst else str(lab)


# -- what a run collects ----------------------------------------------------------------------
class Stage:
    """Compressed trial chunks in an unnamed temporary file beside the output (gone on exit)."""

    def __init__(self, folder: Path):
        self.f = tempfile.TemporaryFile(dir=folder, prefix=".smnet-ingest-")
        self.index: list[tuple[int, int, int]] = []  # (trial, offset, length)

    def put(self, trial: int, chunk: bytes) -> None:
        self.index.append((trial, self.f.tell(), len(chunk)))
        self.f.write(chunk)

    def read(self, offset: int, n: int) -> bytes:
        self.f.seek(offset)
        return self.f.read(n)


@dataclass
class Batch:
    opts: IngestOptions
    ids: list[str]
    commands: np.ndarray  # (n_trials, n_act)
    skipped: list[dict[str, str]] = field(default_factory=list)
    sources: list[tuple[str, str]] = field(default_factory=list)
    frames: Counter = field(default_factory=Counter)
    units: Counter = field(default_factory=Counter)
    readers: Counter = field(default_factory=Counter)
    warnings: Counter = field(default_factory=Counter)

    def bad(self, trial: str, message: str, hint: str | None = None) -> None:
        """A bad trial: the run's error, or with --skip-bad an entry of the skipped list."""
        if not self.opts.skip_bad:
            raise InputError(
                message, hint=hint or "--skip-bad leaves bad trials out (and lists them)"
            )
        self.skipped.append({"trial": trial, "reason": message})

    def good(self, path: str, sha: str, frame: str, unit: str, warnings, reader: str) -> None:
        self.sources.append((path, sha))
        self.frames[frame] += 1
        self.units[unit] += 1
        self.readers[reader] += 1
        self.warnings.update(warnings)


def resolve_device(opts: IngestOptions) -> dict[str, Any]:
    """From --mech (catalogue name or file); else 'custom', sized by --actuators or the table."""
    if not opts.device:
        return {"name": "custom", "n": opts.actuators, "range": None, "spec": None}
    from smnet_cli.devices import get_device

    dev = get_device(opts.device)
    if opts.actuators is not None and opts.actuators != dev.n_actuators:
        raise UsageError(
            f"--actuators {opts.actuators} contradicts device {dev.name} "
            f"({dev.n_actuators} actuators)"
        )
    return {
        "name": dev.name,
        "n": dev.n_actuators,
        "range": tuple(dev.command_range),
        "spec": dev.to_dict(),
    }


def expected_nodes(name: str) -> int | None:
    """A built-in device's surface node count (the rest of its shipped basis, or for a
    per-sample variant its base device's), or None where unknown (a lab's device, no basis)."""
    from smnet_cli.devices import get_device
    from smnet_cli.errors import SmnetError

    try:
        dev = get_device(name)
        if dev.forward is None and dev.extra.get("variant_of"):
            dev = get_device(dev.extra["variant_of"])
    except SmnetError:
        return None
    if dev.forward is None:
        return None
    # the shipped bases' folder (solver.bases, a layer above ingest, loads them): only the rest
    # array is read, not the basis
    path = Path(dev.forward)
    if path.suffix != ".npz":
        path = Path(__file__).resolve().parents[1] / "assets" / "bases" / f"{dev.forward}.npz"
    try:
        with np.load(path) as z:
            return int(z["rest"].shape[0])
    except (OSError, KeyError, ValueError):
        return None


def check_node_count(ref: Reference, device: dict[str, Any]) -> None:
    """Refuse a reference with fewer nodes than the device's model has on its surface: a report
    cut on a line boundary reads as a smaller model, and one report has no other to differ from."""
    if device["spec"] is None:
        return
    want = expected_nodes(device["name"])
    if want is not None and ref.keys.size < want:
        raise InputError(
            f"{ref.keys.size} nodes, but {device['name']}'s model has {want} surface nodes: a "
            "truncated report?",
            ref.source,
            hint="export the report again (every node of the model); for a model of your own "
            "mesh give its device file with --mech FILE",
        )


def check_commands(values: np.ndarray, device: dict[str, Any], where: str, lines=None) -> list:
    """Width against the device; per row None or why not. With no device, the range is recorded."""
    from smnet_cli.io.commands.controls import command_problems

    if device["n"] is None:
        device["n"] = values.shape[1]
    if values.shape[1] != device["n"]:
        raise InputError(
            f"{values.shape[1]} command columns, but {device['name']} has {device['n']} actuators",
            where,
            hint="one column per actuator (plus an optional trial-id column named 'trial')",
        )
    if device["range"] is None:
        ok = np.isfinite(values).all(axis=1)
        device["range"] = (float(values[ok].min()), float(values[ok].max())) if ok.any() else (0, 0)
    return command_problems(values, device["range"], device["name"], where, lines)


def shard_range(n: int, shard: tuple[int, int] | None) -> range:
    """Contiguous blocks, so shards merged in order keep the original trial order."""
    k, parts = shard or (0, 1)
    return range(n * k // parts, n * (k + 1) // parts)


# -- the output -----------------------------------------------------------------------------------
def write_dataset(
    opts: IngestOptions,
    batch: Batch,
    ref: Reference,
    stage: Stage,
    device: dict[str, Any],
    extra: dict[str, Any],
    fixed_order: bool = True,
) -> dict:
    """Write the staged trials atomically; return the run's summary."""
    n = len(stage.index)
    if n == 0:
        raise InputError("no good trials to write", hint="see the skipped list (--json) for why")
    for path in (opts.controls, None if opts.rest in (None, *REST_KEYWORDS) else opts.rest):
        if path is not None:
            batch.sources.insert(0, (str(path), sha256_file(path)))
    for deck in opts.decks or []:
        batch.sources.append((str(deck), sha256_file(deck)))
    if device["spec"] is None and fixed_order:
        _derive_places(batch, ref, stage, device)
    if any("(assumed)" in u for u in batch.units):
        batch.warnings[
            "the files state no length unit: metres assumed (pass --length-unit mm "
            "if the model is in millimetres)"
        ] += 1
    summary = {
        "output": str(opts.output),
        "trials": n,
        "nodes": int(ref.keys.size),
        "instances": [i for i in ref.instances if i],
        "length_unit": "stored in m; files: " + ", ".join(sorted(batch.units)),
        "frame": _counted(batch.frames),
        "rest": f"{ref.what} ({Path(ref.source).name})",
        "commands": "the input decks (*Parameter)" if opts.decks else str(opts.controls),
        "device": device["name"],
        "actuators": device["n"],
        "command_range": list(device["range"]),
        **({"actuator_places": device["derived"]} if device.get("derived") else {}),
        "readers": dict(batch.readers),
        "skipped": batch.skipped,
        "warnings": [f"{w} ({k} trials)" if k > 1 else w for w, k in batch.warnings.items()],
        "shard": None if opts.part is None else f"{opts.part[0] + 1}/{opts.part[1]}",
        **extra,
    }
    meta = RawMeta(
        device=device["name"],
        n_actuators=device["n"],
        command_range=tuple(device["range"]),
        device_spec=device["spec"],
        length_unit="m",
        fixed_node_order=fixed_order,
        sources=batch.sources,
        command_line=opts.command_line or current_command_line(),
        extra={k: v for k, v in summary.items() if k != "output"},
    )
    inst = [ref.instances[int(k) >> LABEL_BITS] for k in ref.keys]
    with RawDatasetWriter(
        opts.output, ref.rest, inst, ref.keys & ((1 << LABEL_BITS) - 1), n, meta, force=opts.force
    ) as w:
        items = list(stage.index)
        for start in range(0, n, 256):  # blocks: small h5py writes cost more than the data
            block = items[start : start + 256]
            trials = [t for t, _, _ in block]
            w.write_chunks(
                start,
                [stage.read(off, k) for _, off, k in block],
                batch.commands[trials],
                [batch.ids[t] for t in trials],
            )
    return summary


def _derive_places(batch: Batch, ref: Reference, stage: Stage, device: dict[str, Any]) -> None:
    """No device file: the actuator table from the trials (`ingest.places`), so the anchored
    model can place its tokens; said in the log and the summary."""
    from smnet_cli.ingest.places import custom_spec, derive_actuators, staged_trials
    from smnet_cli.log import info

    n = device["n"]
    names = device.get("names") or [f"a{j}" for j in range(n)]
    blocks = staged_trials(stage, batch.commands, int(ref.keys.size))
    acts, used = derive_actuators(ref.rest, n, blocks, names)
    device["spec"] = custom_spec(acts, device["range"], used)
    device["derived"] = device["spec"]["extra"]["actuators_derived"]
    info(
        f"no device file: the {n} actuators' places derived from the trials (where each one's "
        f"response is largest, a least-squares fit over {used} trials); --mech FILE gives a table"
    )
    if used < n + 1:
        batch.warnings[
            f"{used} trials for {n} actuators: too few to fit each actuator's response, its "
            "derived place is rough (give at least actuators + 1 trials, or --mech FILE)"
        ] += 1


def _counted(c: Counter) -> str:
    if len(c) == 1:
        return next(iter(c))
    top = "; ".join(f"{k} ({v} trials)" for k, v in c.most_common(3))
    return top + (f"; and {len(c) - 3} more" if len(c) > 3 else "")
