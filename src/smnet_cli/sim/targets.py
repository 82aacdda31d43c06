"""Sculpted targets: the device's rest surface shaped by hand-like features no command made.

What users bring is not what random commands make: a clay model has dents and bulges, ridges and
grooves, embossed or engraved strokes and letters, and is twisted, bent or tapered as a whole,
often past what the device can reach. `sculpt` draws 1-4 such features per target, each with a
random place, size, sign and amplitude; amplitudes are relative to the device's reach (the 95th
percentile of node displacements under uniform random commands, `reach`) and go up to twice it.

A target is a displacement of the rest nodes, so targets are stored in the raw-dataset schema
(`smnet targets`, io.datasets.raw) with NaN commands: no command made them.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from smnet_cli.geometry.scanner import scan_like, surface_normals
from smnet_cli.options.targets import TargetOptions

KINDS = ("bump", "ridge", "stroke", "letter", "twist", "bend", "taper")
AMPLITUDE = (0.3, 2.0)  # times the device's reach

# A small stroke font on the unit square: polylines, enough to make letters of clay
LETTERS: dict[str, list[list[tuple[float, float]]]] = {
    "L": [[(0, 1), (0, 0), (0.7, 0)]],
    "T": [[(0, 1), (1, 1)], [(0.5, 1), (0.5, 0)]],
    "V": [[(0, 1), (0.5, 0), (1, 1)]],
    "X": [[(0, 0), (1, 1)], [(0, 1), (1, 0)]],
    "Z": [[(0, 1), (1, 1), (0, 0), (1, 0)]],
    "N": [[(0, 0), (0, 1), (1, 0), (1, 1)]],
    "H": [[(0, 0), (0, 1)], [(1, 0), (1, 1)], [(0, 0.5), (1, 0.5)]],
    "M": [[(0, 0), (0, 1), (0.5, 0.4), (1, 1), (1, 0)]],
    "E": [[(1, 1), (0, 1), (0, 0), (1, 0)], [(0, 0.5), (0.7, 0.5)]],
    "C": [[(1, 0.9), (0.5, 1), (0.05, 0.7), (0.05, 0.3), (0.5, 0), (1, 0.1)]],
    "S": [[(1, 0.9), (0.5, 1), (0.05, 0.75), (0.95, 0.25), (0.5, 0), (0, 0.1)]],
}


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _frame(normal: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the plane normal to `normal`, at a random angle."""
    a = _unit(np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0]))
    b = np.cross(normal, a)
    t = rng.uniform(0, 2 * np.pi)
    return np.cos(t) * a + np.sin(t) * b, -np.sin(t) * a + np.cos(t) * b


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of 2-D points p (n, 2) to the segment a-b."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-30), 0, 1)  # (n,)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


class Sculptor:
    """Draws features on one device's rest surface (n, 3) with outward normals (n, 3)."""

    def __init__(self, rest: np.ndarray, normals: np.ndarray, reach: float):
        self.rest, self.normals, self.reach = rest, normals, reach
        self.centre = rest.mean(axis=0)
        self.size = float(np.linalg.norm(np.ptp(rest, axis=0)))  # the diagonal
        self.kinds: dict[str, Callable] = {k: getattr(self, f"_{k}") for k in KINDS}

    def _along_normal(self, weight: np.ndarray) -> np.ndarray:
        return weight[:, None] * self.normals  # (n, 3)

    def _bump(self, rng):  # a dent or a bulge
        c = self.rest[rng.integers(len(self.rest))]
        r = self.size * rng.uniform(0.04, 0.2)
        return self._along_normal(np.exp(-((self.rest - c) ** 2).sum(1) / (2 * r * r)))

    def _ridge(self, rng):  # a ridge or a groove: a band around the shape
        m = _unit(rng.standard_normal(3))
        off = (self.rest - self.centre) @ m - rng.uniform(-0.25, 0.25) * self.size
        w = self.size * rng.uniform(0.015, 0.06)
        return self._along_normal(np.exp(-(off**2) / (2 * w * w)))

    def _polylines(self, rng, lines: list[list[tuple[float, float]]]):
        """Embossed/engraved polylines on one face (a random one of a cube, a plate's top)."""
        face = self.normals[rng.integers(len(self.normals))]
        on = self.normals @ face > 0.9  # (n,) points of that face
        u, v = _frame(face, rng)
        pts = self.rest[on] - self.rest[on].mean(axis=0)
        q = np.stack([pts @ u, pts @ v], axis=1)  # (m, 2) face coordinates
        half = np.abs(q).max() * rng.uniform(0.35, 0.8)
        shift = rng.uniform(-0.2, 0.2, size=2) * np.abs(q).max()
        d = np.full(len(q), np.inf)
        for line in lines:
            p = (np.asarray(line, dtype=float) * 2 - 1) * half + shift  # (k, 2)
            for a, b in zip(p[:-1], p[1:], strict=True):
                d = np.minimum(d, _segment_distance(q, a, b))
        w = half * rng.uniform(0.06, 0.15)
        weight = np.zeros(len(self.rest))
        weight[on] = np.exp(-(d**2) / (2 * w * w))
        return self._along_normal(weight)

    def _stroke(self, rng):  # a free stroke: a random walk of 2-5 points
        k = rng.integers(2, 6)
        return self._polylines(rng, [[tuple(x) for x in rng.uniform(0, 1, size=(k, 2))]])

    def _letter(self, rng):
        return self._polylines(rng, LETTERS[sorted(LETTERS)[rng.integers(len(LETTERS))]])

    def _axis(self, rng) -> tuple[np.ndarray, np.ndarray]:
        """A random axis k through the centre, and each point's coordinate along it / size."""
        k = np.eye(3)[rng.integers(3)] if rng.random() < 0.7 else _unit(rng.standard_normal(3))
        return k, (self.rest - self.centre) @ k / self.size

    def _twist(self, rng):  # rotation about k growing along k
        k, s = self._axis(rng)
        x = self.rest - self.centre
        return np.cross(k, x) * s[:, None]  # first-order rotation by an angle proportional to s

    def _bend(self, rng):  # a parabolic bend of the k axis towards j
        k, s = self._axis(rng)
        j = _unit(np.cross(k, rng.standard_normal(3)))
        return (s**2)[:, None] * j

    def _taper(self, rng):  # cross-sections scaled along k
        k, s = self._axis(rng)
        x = self.rest - self.centre
        lateral = x - np.outer(x @ k, k)
        return s[:, None] * lateral / self.size

    def sculpt(self, rng: np.random.Generator) -> tuple[np.ndarray, list[dict]]:
        """One target's displacement (n, 3) and its recipe (kind, amplitude in m)."""
        total = np.zeros_like(self.rest)
        recipe = []
        for _ in range(rng.integers(1, 5)):
            kind = KINDS[rng.integers(len(KINDS))]
            d = self.kinds[kind](rng)
            peak = float(np.linalg.norm(d, axis=1).max()) or 1.0
            amp = self.reach * rng.uniform(*AMPLITUDE) * (1 if rng.random() < 0.5 else -1)
            total += d * (amp / peak)
            recipe.append({"kind": kind, "amplitude_m": round(amp, 9)})
        return total, recipe


def reach(forward, command_range: tuple[float, float], seed: int = 0, n: int = 64) -> float:
    """The device's reach: the 95th percentile of node displacement norms under uniform commands."""
    lo, hi = command_range
    c = np.random.default_rng(seed).uniform(lo, hi, size=(n, forward.n_actuators))
    d = forward.displacement(c)  # (n, nodes, 3)
    return float(np.percentile(np.linalg.norm(d, axis=-1), 95))


def target_scan(
    surface: np.ndarray,
    normals: np.ndarray,
    seed: int,
    index: int,
    return_strays: bool = False,
    field=None,
):
    """Target `index`'s scanner-like scan (`geometry.scanner.scan_like`, seeded by (seed, index,
    1)), as `smnet targets --write-ply` writes it; `return_strays` also marks its stray points,
    so a benchmark can replay a written scan without them (`bench/real_scans.py`). With `field`
    (the all-over regime), `surface` is the rest surface and the field displaces each scanned
    point."""
    rng = np.random.default_rng([seed, index, 1])
    return scan_like(surface, normals, rng, return_strays=return_strays, field=field)


def sculptor_for(device, forward, regime: str, scale: float, normals: np.ndarray):
    """The regime's sculptor on `forward`'s rest surface; both have `sculpt(rng)` whose first
    two results are the displacement at the rest nodes (n, 3) and the recipe."""
    rest = np.asarray(forward.rest, dtype=np.float64)
    if str(regime) == "all-over":
        from smnet_cli.sim.allover import AllOver, cell_size

        return AllOver(rest, normals, scale, cell_size(rest, device.kind, device.n_actuators))
    return Sculptor(rest, normals, scale)


def draw_target(sculptor, seed: int, index: int):
    """Target `index` of a seed: (displacement (n, 3), recipe, field or None)."""
    out = sculptor.sculpt(np.random.default_rng([seed, index]))
    return out if len(out) == 3 else (*out, None)


def write_targets(
    path,
    device,
    forward,
    opts: TargetOptions | None = None,
    on_target: Callable[..., None] | None = None,
    **kw,
) -> dict:
    """Sculpt `opts.n` targets of `device` (rest surface from its forward model) into a raw
    dataset at `path` (without `opts`, TargetOptions(**kw) for this device: n=..., seed=...).

    Target i is drawn from the stream (seed, i), so any subset reproduces; `on_target(i, id,
    displacement, field)` sees each one (e.g. to write it as a scan; `field` is None but in the
    all-over regime). Returns the run's summary."""
    from smnet_cli.io.datasets.raw import RawDatasetWriter, compress_trial
    from smnet_cli.log import progress
    from smnet_cli.sim.dataset import device_meta

    opts = opts or TargetOptions(device.name, Path(path), **kw)
    n, seed, amplitude, force = opts.n, opts.seed, opts.amplitude, opts.force
    rest = np.asarray(forward.rest, dtype=np.float64)
    scale = reach(forward, device.command_range, seed) * amplitude
    regime = str(getattr(opts, "regime", "features"))
    sculptor = sculptor_for(device, forward, regime, scale, surface_normals(rest, device.kind))
    width = max(5, len(str(n)))
    ids = [f"target_{i + 1:0{width}d}" for i in range(n)]
    if regime == "all-over":
        from smnet_cli.sim.allover import BODIES

        counts = dict.fromkeys(("word", "dents", *BODIES), 0)
    else:
        counts = dict.fromkeys(KINDS, 0)
    extra = {
        "generator": "smnet targets",
        "kind": "sculpted-targets",
        "regime": regime,
        "labelled": False,  # commands are NaN: no command made these shapes
        "seed": seed,
        "amplitude": amplitude,
        "reach_m": scale / amplitude,
        "features": counts,
    }
    meta = device_meta(device, extra)
    nan = np.full(device.n_actuators, np.nan)
    labels = np.arange(1, len(rest) + 1)
    with (
        RawDatasetWriter(path, rest, [device.name] * len(rest), labels, n, meta, force) as w,
        progress(f"Sculpting {device.name} targets", n) as advance,
    ):
        for i in range(n):
            d, recipe, fld = draw_target(sculptor, seed, i)
            for f in recipe:
                counts[f["kind"]] += 1
            w.write_chunk(i, compress_trial(d.astype(np.float32)), nan, ids[i])
            if on_target is not None:
                on_target(i, ids[i], d, fld)
            advance(1)
        w.update_extra({"features": counts})
    return {
        "output": str(path),
        "device": device.name,
        "targets": n,
        "regime": regime,
        "seed": seed,
        "reach_m": scale / amplitude,
        "features": counts,
    }
