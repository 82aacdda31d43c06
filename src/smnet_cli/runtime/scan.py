"""A raw scan -> the model's normalised frame, exactly as the training set was prepared, with
checks that the scan looks like the device the model was trained for.

    prep = prepare(points, meta, align=True, remove_outliers=True, seed=0, name="scan.ply")
    prep.points      # (N, 3) float32, ready for `Predictor.predict`
    prep.warnings    # plausibility warnings (also in invert's --json summary)

Strays are dropped first (unless `keep_strays`, for the benchmarks that measure them): far
strays, isolated points farther out than any point that is not (`geometry.outliers.far_strays`),
which alone would set the frame's scale, then strays off the surface nearer in
(`geometry.outliers.surface_strays`), which would pull the closed loop's answer towards them.
Reported as a warning and in the info (`strays_removed`, both kinds).

Checks (an error stops the scan; a warning is reported with its answer):

- point count: fewer than 1/20 of the model's N (or 16) is an error, fewer than N after
  voxel averaging (points get repeated) a warning;
- a cube device's scan whose points are (nearly) coplanar is an error (a photo, a single face);
- extents: the prepared cloud's per-axis extents against the range seen in the training data
  (`geometry.extent_lo/hi` in the metadata): off by more than 35% of the rest size is an error
  (another device, a plate for a cube, a scan lying on its side), by more than 10% a warning;
- `--align` with an ICP residual above 15% of the rest size is a warning (a poor fit; a
  deformed target itself sits 5-10% off the rest shape).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from smnet_cli.errors import InputError
from smnet_cli.runtime.metadata import ModelMeta

EXTENT_WARN, EXTENT_ERROR = 0.10, 0.35  # fractions of the rest shape's largest extent
COPLANAR = 0.02  # smallest / largest principal spread below which a cube scan is flat
ICP_WARN = 0.15  # deformed targets sit ~5-10% off the rest shape: only a poor fit warns


@dataclass
class PreparedScan:
    name: str
    points: np.ndarray  # (N, 3) float32 normalised frame
    n_input: int
    info: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    # (D, 3) the scan at its own density in the same orientation: the closed loop's target
    dense: np.ndarray | None = None
    # (centroid (3,), largest norm) of all the scan's points that `dense` was drawn from: the
    # unit frame the loop matches `dense` in (`ClosedLoop.run(unit=...)`), the judge's
    dense_frame: tuple[np.ndarray, float] | None = None

    def turn(self, rotation: np.ndarray) -> None:
        """Record a turn of the prepared cloud about its centroid (`solver.orient.rotate`)."""
        self.info["turn"] = {
            "rotation": np.asarray(rotation, dtype=np.float64).tolist(),
            "centre": self.points.mean(axis=0).astype(np.float64).tolist(),
        }

    def turn_dense(self, rotation: np.ndarray) -> None:
        """Turn the closed loop's target and its unit frame's centre as `solver.orient.rotate`
        turns the prepared cloud: about the target's centroid."""
        from smnet_cli.solver.orient import rotate

        if self.dense is None:
            return
        r = np.asarray(rotation, dtype=np.float64)
        if self.dense_frame is not None:  # the centre moves as the points do; norms stay
            c = self.dense.mean(axis=0)
            centre, scale = self.dense_frame
            self.dense_frame = ((centre - c) @ r + c, scale)
        self.dense = rotate(self.dense, r)

    def to_scan(self, cloud: np.ndarray) -> np.ndarray:
        """A cloud (K, 3) in this scan's prepared frame -> the scan's own coordinates (K, 3)
        float64: the turn `--orient auto` chose undone, then the normalisation (and ICP) of
        `preprocess.cloud.prepare_scan` inverted, so that it overlays the scan as read."""
        q = np.asarray(cloud, dtype=np.float64).reshape(-1, 3)
        turn = self.info.get("turn")
        if turn is not None:  # rotate() is (p - c) @ r + c: undone by (q - c) @ r.T + c
            c = np.asarray(turn["centre"])
            q = (q - c) @ np.asarray(turn["rotation"]).T + c
        # every point-cloud record keeps it (fixed-node-order models, which lack it, invert refuses)
        back = self.info["to_input"]
        return q @ np.asarray(back["matrix"]) + np.asarray(back["offset"])  # (K, 3)


def rest_points(meta: ModelMeta) -> np.ndarray | None:
    rest = meta.geometry.get("rest_points")
    return None if not rest else np.asarray(rest, dtype=np.float64).reshape(-1, 3)


def prepare(
    points: np.ndarray,
    meta: ModelMeta,
    *,
    align: bool = False,
    remove_outliers: bool = False,
    keep_strays: bool = False,
    seed: int = 0,
    name: str = "<scan>",
    dense: int = 0,
) -> PreparedScan:
    """Apply the model's recorded preprocessing to one scan (M, 3) and check it. `dense` > 0:
    also keep up to that many of the scan's own points (`preprocess.cloud.prepare_scan`)."""
    from smnet_cli.preprocess.cloud import prepare_scan

    p = np.asarray(points, dtype=np.float64)
    n_model = int(meta.preprocess.get("points") or 0)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise InputError(f"expected a non-empty (M, 3) point array, got shape {p.shape}", name)
    if not np.isfinite(p).all():
        raise InputError(
            "the scan has NaN or infinite coordinates",
            name,
            hint="remove invalid points from the scan first",
        )
    floor = max(16, n_model // 20)
    if len(p) < floor:
        raise InputError(
            f"{len(p)} points: far too few for a model that reads {n_model} points "
            f"(at least {floor} needed)",
            name,
            hint="is this the full scan of the device?",
        )
    warnings: list[str] = []
    n_read, strays = len(p), 0
    if not keep_strays:
        from smnet_cli.geometry.outliers import far_strays, surface_strays

        keep = far_strays(p)
        far = int((~keep).sum())
        p = p[keep] if far else p
        keep = surface_strays(p)
        off = int((~keep).sum())
        p = p[keep] if off else p
        strays = far + off
        if strays:
            warnings.append(f"dropped {_stray_words(far, off)}")
    kind = str(meta.device_spec.get("kind", "cube"))
    if kind == "cube":
        spread = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)  # (3,) principal spreads
        if spread[2] < COPLANAR * spread[0]:
            raise InputError(
                f"all points are (nearly) coplanar, but {meta.device_name} is a cube device",
                name,
                hint="scan the whole device, or use a model for a plate device",
            )
    ref = rest_points(meta)
    if align and ref is None:
        raise InputError(
            "--align needs the rest shape, which this model's metadata lacks",
            hint="re-export the model with this smnet version",
        )
    try:
        q, info = prepare_scan(
            p,
            meta.preprocess,
            align=ref if align else None,
            remove_outliers=remove_outliers,
            seed=seed,
            return_info=True,
            dense=dense,
        )
    except InputError as exc:
        raise InputError(str(exc), name, hint=exc.hint) from None
    if info.get("repeated_points"):
        warnings.append(
            f"only {info.get('after_voxel')} points after voxel averaging, the model reads "
            f"{n_model}: {info['repeated_points']} were repeated (a sparse scan)"
        )
    warnings += _extent_warnings(q, meta, name)
    size = _rest_size(meta)
    icp = info.get("icp")
    if icp and size and icp["rmse"] > ICP_WARN * size:
        warnings.append(
            f"alignment residual {icp['rmse']:.3g} is {icp['rmse'] / size:.0%} of the "
            "device size: the scan may not match the device"
        )
    dense_points = info.pop("dense_points", None)
    dense_frame = info.pop("dense_frame", None)
    if strays:
        info["strays_removed"] = strays
    q = np.ascontiguousarray(q, dtype=np.float32)
    return PreparedScan(name, q, n_read, info, warnings, dense_points, dense_frame)


def _rest_size(meta: ModelMeta) -> float | None:
    ext = meta.geometry.get("rest_extent")
    return float(max(ext)) if ext else None


def _extent_warnings(q: np.ndarray, meta: ModelMeta, name: str) -> list[str]:
    g = meta.geometry
    lo, hi, size = g.get("extent_lo"), g.get("extent_hi"), _rest_size(meta)
    if lo is None or hi is None or not size:
        return []
    ext = np.ptp(q, axis=0)  # (3,)
    off = np.maximum(np.asarray(lo) - ext, ext - np.asarray(hi))  # (3,) > 0 outside the range
    worst = int(np.argmax(off))
    frac = float(off[worst]) / size
    if frac <= EXTENT_WARN:
        return []
    what = (
        f"its {'xyz'[worst]} extent {ext[worst]:.3g} (normalised) is outside the "
        f"{lo[worst]:.3g}..{hi[worst]:.3g} seen in {meta.device_name}'s training data"
    )
    if frac > EXTENT_ERROR:
        hint = "check that the scan is of this device, upright (z up), or pass --align"
        if meta.preprocess.get("scale") == "rest":  # a fixed scale: the scan's unit matters
            unit = meta.device_spec.get("length_unit", "m")
            hint += f"; this model needs scans in {unit}, the device's length unit"
        raise InputError(
            f"the scan does not look like the {meta.device_name} device: {what}", name, hint=hint
        )
    return [f"{what}: the scan may not match the device"]


def _stray_words(far: int, off: int) -> str:
    """'N stray point(s) far outside the scan, which would set its scale', '... off its surface,
    which would pull the answer', or both kinds with their counts."""
    n = far + off
    head = f"{n} stray point{'s' * (n > 1)}"
    far_w, off_w = (
        "far outside the scan, which would set its scale",
        "off its surface, which would pull the answer",
    )
    if far and off:
        return f"{head} ({far} {far_w}; {off} {off_w})"
    return f"{head} {far_w if far else off_w}"
