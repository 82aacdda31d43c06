"""Fit a forward surrogate (commands -> surface) from a lab's own FEA dataset.

Linear: displacement(c) = d0 + B c, by least squares over all trials, streamed through the normal
equations so 20,000 trials x 7,000 nodes never sit in memory. Quadratic: adds terms c_a c_b for each
actuator and its nearest neighbours (by actuator centre, or by response similarity when the device
has no table), with a small ridge penalty: the cheapest nonlinearity that captures "a bulge grows
faster than linearly" and neighbour coupling. Both are `ForwardModel`s, like the shipped bases.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from smnet_cli.errors import InputError, UsageError
from smnet_cli.io.datasets.raw import RawDataset
from smnet_cli.options.fit_forward import FitForwardOptions
from smnet_cli.solver.forward import ForwardModel


@dataclass
class FitReport:
    method: str
    train_trials: int
    test_trials: int
    r2: float  # R2 of the held-out displacements (uniform over coordinates)
    node_error_mean: float  # mean over held-out trials and nodes of |predicted - true|, metres
    node_error_p95: float
    node_error_max: float
    linear_r2: float | None = None  # the linear fit's R2 on the same trials, for comparison

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def neighbour_pairs(centres: np.ndarray, k: int) -> np.ndarray:
    """(P, 2) pairs (a, b), a <= b: each actuator with itself and its k nearest actuators."""
    from scipy.spatial import cKDTree

    a_count = len(centres)
    k = min(k, a_count - 1)
    pairs = {(a, a) for a in range(a_count)}
    if k > 0:
        _, idx = cKDTree(centres).query(centres, k=k + 1)  # (A, k+1), first column is self
        for a in range(a_count):
            for b in idx[a, 1:]:
                pairs.add((min(a, int(b)), max(a, int(b))))
    return np.array(sorted(pairs), dtype=np.int32)


def _features(c: np.ndarray, pairs: np.ndarray | None) -> np.ndarray:
    """commands (b, A) -> design rows (b, 1 + A [+ P]): intercept, linear, pair products."""
    cols = [np.ones((len(c), 1)), c]
    if pairs is not None:
        cols.append(c[:, pairs[:, 0]] * c[:, pairs[:, 1]])
    return np.concatenate(cols, axis=1)


def _solve(
    ds: RawDataset, rows: np.ndarray, pairs: np.ndarray | None, ridge: float, chunk: int
) -> np.ndarray:
    """Least squares over the trials `rows` -> coefficients (F, n*3)."""
    commands = ds.commands
    f = 1 + ds.meta.n_actuators + (0 if pairs is None else len(pairs))
    gram = np.zeros((f, f))
    rhs = np.zeros((f, ds.n_nodes * 3))
    for s in range(0, len(rows), chunk):
        r = rows[s : s + chunk]
        x = _features(commands[r], pairs)  # (b, F)
        d = ds.displacement(np.sort(r))  # h5py needs increasing indices
        ds.refuse_non_finite("displacement", d, np.sort(r))  # one NaN would make all NaN
        order = np.argsort(np.argsort(r))
        y = d.reshape(len(r), -1)[order].astype(np.float64)  # (b, n*3), aligned with r
        gram += x.T @ x
        rhs += x.T @ y
    reg = ridge * np.trace(gram) / f * np.eye(f)
    reg[0, 0] = 0.0  # never shrink the intercept
    try:
        coef = np.linalg.solve(gram + reg, rhs)
    except np.linalg.LinAlgError:
        coef = None
    if coef is None or not np.isfinite(coef).all():
        raise InputError(
            "the trials' commands do not determine the surrogate (an actuator that never "
            "moves, or two that always move together)",
            ds.path,
            hint="raise --ridge (e.g. 1e-6), or simulate or ingest trials that vary every actuator",
        )
    return coef


def _score(
    ds: RawDataset, rows: np.ndarray, coef: np.ndarray, pairs: np.ndarray | None, chunk: int
) -> tuple[float, np.ndarray]:
    """Held-out R2 (uniform average over coordinates) and per-(trial, node) errors."""
    commands = ds.commands
    n3 = ds.n_nodes * 3
    sums, sq, res = np.zeros(n3), np.zeros(n3), np.zeros(n3)
    errors = []
    for s in range(0, len(rows), chunk):
        r = np.sort(rows[s : s + chunk])
        y = ds.displacement(r).reshape(len(r), -1).astype(np.float64)  # (b, n*3)
        ds.refuse_non_finite("displacement", y, r)
        p = _features(commands[r], pairs) @ coef
        sums += y.sum(0)
        sq += (y**2).sum(0)
        res += ((y - p) ** 2).sum(0)
        errors.append(np.linalg.norm((y - p).reshape(len(r), -1, 3), axis=2).ravel())
    n = len(rows)
    ss_tot = sq - sums**2 / n
    valid = ss_tot > 1e-30  # coordinates that never move (fixed nodes) carry no R2
    r2 = float(np.mean(1.0 - res[valid] / ss_tot[valid])) if valid.any() else 1.0
    return r2, np.concatenate(errors)


def held_out(test: float, n_trials: int) -> int:
    """`--test`: a fraction in [0, 1) or a whole count below n_trials -> trials held out."""
    ok = 0 <= test < 1 or (float(test).is_integer() and 1 <= test < n_trials)
    if not ok:
        raise UsageError(
            f"--test {test:g}: the dataset has {n_trials} trials; give a fraction in [0, 1) "
            f"or a whole number of trials from 1 to {n_trials - 1}"
        )
    return int(round(test * n_trials)) if test < 1 else int(test)


def fit_forward(
    path, opts: FitForwardOptions | None = None, **kw: Any
) -> tuple[ForwardModel, FitReport]:
    """Fit a linear or quadratic surrogate on the raw dataset at `path`; score on held-out trials.
    Keywords (`method="quadratic"`, ...) build the options, or replace some of `opts`."""
    o = FitForwardOptions(**kw) if opts is None else replace(opts, **kw)
    method, test, seed = o.method, o.test, o.seed
    neighbours, ridge, chunk = o.neighbours, o.ridge, o.chunk
    if method not in ("linear", "quadratic"):
        raise InputError(f"unknown method {method!r}", hint="use linear or quadratic")
    with RawDataset(path) as ds:
        if not ds.meta.fixed_node_order:
            raise InputError(
                "the dataset has no fixed node order; a response basis needs the same nodes in every trial",
                path,
            )
        a = ds.meta.n_actuators
        if not np.isfinite(ds.rest).all():
            raise InputError(
                "dataset /rest has NaN or infinite positions", path, hint="write it again"
            )
        ds.refuse_non_finite(
            "commands",
            ds.commands,
            hint="a surrogate needs the command of every trial (a targets set has none); "
            "re-ingest or re-simulate those trials, or drop them",
        )
        n_test = held_out(test, ds.n_trials)
        n_train = ds.n_trials - n_test
        n_feat = 1 + a + (0 if method == "linear" else a * (neighbours + 1))
        if n_train < n_feat:
            fixes = ["simulate or ingest more trials"]
            if n_test:
                fixes.append("hold out fewer with --test")
            if method != "linear":
                fixes.append("use --method linear")
            raise InputError(
                f"{n_train} training trials cannot determine {n_feat} coefficients per coordinate",
                path,
                hint=", or ".join(fixes),
            )
        perm = np.random.default_rng(seed).permutation(ds.n_trials)
        train_rows, test_rows = perm[:n_train], perm[n_train:]

        lin = _solve(ds, train_rows, None, ridge, chunk)
        pairs = None
        coef = lin
        if method == "quadratic":
            spec = ds.meta.device_spec or {}
            if spec.get("actuators"):
                centres = np.array([x["centre"] for x in spec["actuators"]], dtype=float)
            else:  # no actuator table: neighbours by similarity of their linear responses
                centres = lin[1 : 1 + a]
            pairs = neighbour_pairs(centres, neighbours)
            coef = _solve(ds, train_rows, pairs, ridge, chunk)

        lin_r2 = None
        if len(test_rows):
            r2, err = _score(ds, test_rows, coef, pairs, chunk)
            if method != "linear":
                lin_r2, _ = _score(ds, test_rows, lin, None, chunk)
        else:
            r2, err = float("nan"), np.array([np.nan])
        n = ds.n_nodes
        rest = ds.rest + coef[0].reshape(n, 3)  # the intercept is the zero-command displacement
        basis = coef[1 : 1 + a].reshape(a, n, 3)
        quad = None if pairs is None else coef[1 + a :].reshape(len(pairs), n, 3)
        meta = {
            "device": ds.meta.device,
            "device_spec": ds.meta.device_spec,
            "command_range": list(ds.meta.command_range),
            "method": method,
            "source": str(path),
            "trials": ds.n_trials,
            "seed": seed,
            "surface_only": ds.meta.surface_only,
        }
        model = ForwardModel(rest=rest, basis=basis, meta=meta, quad=quad, quad_pairs=pairs)
        report = FitReport(
            method=method,
            train_trials=n_train,
            test_trials=len(test_rows),
            r2=r2,
            node_error_mean=float(np.nanmean(err)),
            node_error_p95=float(np.nanpercentile(err, 95)),
            node_error_max=float(np.nanmax(err)),
            linear_r2=lin_r2,
        )
        meta["fit"] = report.to_dict()
        return model, report
