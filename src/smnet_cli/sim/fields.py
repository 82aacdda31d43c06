"""Random command tables: the distributions of `smnet simulate --dist`.

Uniform, normal, sparse and binary draw each actuator independently. `smooth` draws a Gaussian
random field over the actuators' rest positions (`Actuator.centre`): neighbouring actuators get
similar commands, as a sculpted target asks of them, at a length scale picked per trial from
`length_scales` (fractions of the device's size; several scales mixed). A mixture
`uniform:0.5,smooth:0.3,sparse:0.2` draws each trial's distribution by weight.

Everything is a function of the seed and the trial's row, so a shard draws the same rows as the
full run.
"""

from __future__ import annotations

import numpy as np

from smnet_cli.errors import UsageError

BASIC = ("uniform", "normal", "sparse", "binary", "smooth")
LENGTH_SCALES = (0.15, 0.3, 0.6)  # fractions of the device's size


def parse_mixture(spec: str) -> dict[str, float]:
    """`NAME` or `NAME:WEIGHT,NAME:WEIGHT,...` -> {name: weight}, weights summing to 1."""
    out: dict[str, float] = {}
    for part in spec.split(","):
        name, _, w = part.strip().partition(":")
        if name not in BASIC:
            raise UsageError(
                f"--dist {spec!r}: unknown distribution {name!r}",
                hint=f"one of {', '.join(BASIC)}, or a mixture such as uniform:0.5,smooth:0.5",
            )
        try:
            weight = float(w) if w else 1.0
        except ValueError:
            raise UsageError(f"--dist {spec!r}: weight {w!r} of {name} is not a number") from None
        if not weight > 0 or name in out:
            raise UsageError(f"--dist {spec!r}: each name once, with a positive weight")
        out[name] = weight
    total = sum(out.values())
    return {k: v / total for k, v in out.items()}


def parse_scales(text: str) -> tuple[float, ...]:
    """`--length-scale 0.15,0.3,0.6` -> (0.15, 0.3, 0.6); each in (0, 10]."""
    try:
        scales = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise UsageError(
            f"--length-scale {text!r}: expected numbers, e.g. 0.15,0.3,0.6",
            hint="fractions of the device's size, comma-separated",
        ) from None
    if not scales or not all(0 < s <= 10 for s in scales):
        raise UsageError(f"--length-scale {text!r}: each scale must be in (0, 10]")
    return scales


def _factors(centres: np.ndarray, scales: tuple[float, ...]) -> list[np.ndarray]:
    """Per length scale, L with L L^T = the squared-exponential covariance of the actuators."""
    c = np.asarray(centres, dtype=np.float64)  # (A, 3)
    size = float(np.linalg.norm(np.ptp(c, axis=0))) or 1.0
    d2 = ((c[:, None, :] - c[None, :, :]) ** 2).sum(-1)  # (A, A)
    out = []
    for s in scales:
        k = np.exp(-d2 / (2 * (s * size) ** 2))
        w, v = np.linalg.eigh(k)  # PSD square root: Cholesky fails on long, smooth scales
        out.append(v * np.sqrt(np.clip(w, 0, None)))
    return out


def _basic(name, rng, n, n_act, lo, hi, sigma, density, factors):
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    if name == "uniform":
        return rng.uniform(lo, hi, size=(n, n_act))
    if name == "normal":
        return np.clip(mid + sigma * half * rng.standard_normal((n, n_act)), lo, hi)
    if name == "sparse":
        rest = 0.0 if lo <= 0.0 <= hi else mid
        active = rng.random((n, n_act)) < density
        return np.where(active, rng.uniform(lo, hi, size=(n, n_act)), rest)
    if name == "binary":
        return np.where(rng.random((n, n_act)) < 0.5, lo, hi)
    # smooth: a unit-variance field at a per-trial scale, an amplitude per trial around sigma
    pick = rng.integers(len(factors), size=n)
    z = rng.standard_normal((n, n_act))
    field = np.empty((n, n_act))
    for k, f in enumerate(factors):
        rows = pick == k
        field[rows] = z[rows] @ f.T  # (r, A)
    amp = sigma * half * rng.uniform(0.5, 2.0, size=(n, 1))
    return np.clip(mid + amp * field, lo, hi)


def sample(
    n: int,
    n_act: int,
    command_range: tuple[float, float],
    dist: str,
    seed: int,
    sigma: float = 0.5,
    density: float = 0.1,
    centres: np.ndarray | None = None,
    length_scales: tuple[float, ...] = LENGTH_SCALES,
) -> tuple[np.ndarray, dict[str, int]]:
    """(n, n_act) commands inside the range, and how many trials each distribution drew."""
    lo, hi = (float(x) for x in command_range)
    mix = parse_mixture(dist)
    factors = None
    if "smooth" in mix:
        if centres is None:
            raise UsageError("--dist smooth needs the actuators' positions (a device)")
        factors = _factors(centres, length_scales)
    rng = np.random.default_rng(seed)
    if len(mix) == 1:  # one distribution: the stream of earlier releases, unchanged
        (name,) = mix
        return _basic(name, rng, n, n_act, lo, hi, sigma, density, factors), {name: n}
    names = list(mix)
    choice = rng.choice(len(names), size=n, p=[mix[k] for k in names])
    out = np.empty((n, n_act))
    counts = {}
    for k, name in enumerate(names):
        rows = np.flatnonzero(choice == k)
        sub = np.random.default_rng([seed, k])  # each part its own stream: weights don't shift it
        out[rows] = _basic(name, sub, rows.size, n_act, lo, hi, sigma, density, factors)
        counts[name] = int(rows.size)
    return out, counts
