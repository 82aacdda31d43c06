"""Figures for training and evaluation (matplotlib, Agg backend, written atomically as PNG).

- `learning_curve`: train/test loss per epoch (log scale) and test R2.
- `actuator_error_map`: mean absolute command error per actuator, laid out as the device is: a
  6x6 grid for a plate (the paper's Fig. 3b), the unfolded cube for a cube device (Fig. 3f): the
  top face above the four sides, the bottom below. Voxel devices (thermal, pneumatic: 152 surface
  cells) show each face's 6x6 cells, so edge cells appear on two or three faces.
- `point_error_map`: reproduction error of the surface (Fig. 3c/3g): each face of the rest shape
  cut into 30x30 cells, the mean point error in each, on the same unfolded net.
- `compare_bars`: R2 per model (mean and std over repeats), for `smnet eval --compare`.

Every function takes plain numpy arrays and the device description (dict), never torch.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from smnet_cli.atomic import atomic_path

# Unfolded cube: face -> (row, col) in a 3 x 4 net, and its in-face axes (h, v) as signed
# coordinate indices, chosen so that cells adjacent across a fold are adjacent in the picture.
NET = {"+z": (0, 1), "-x": (1, 0), "-y": (1, 1), "+x": (1, 2), "+y": (1, 3), "-z": (2, 1)}
FACE_AXES = {  # face -> ((axis, sign) of h, (axis, sign) of v)
    "+z": ((0, 1), (1, 1)),
    "-y": ((0, 1), (2, 1)),
    "+x": ((1, 1), (2, 1)),
    "+y": ((0, -1), (2, 1)),
    "-x": ((1, -1), (2, 1)),
    "-z": ((0, 1), (1, -1)),
}
FACES = tuple(NET)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | os.PathLike, force: bool) -> Path:
    with atomic_path(path, force=force) as tmp:
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight")
    _pyplot().close(fig)
    return Path(path)


# ---------------------------------------------------------------------------------------------
def learning_curve(rows: list[dict[str, Any]], path, title: str = "", force: bool = True) -> Path:
    """rows: metrics.csv rows (epoch, train_loss, test_loss, test_r2, ...)."""
    plt = _pyplot()
    ep = [float(r["epoch"]) for r in rows]  # fractional for evaluations inside an epoch
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot(ep, [float(r["train_loss"]) for r in rows], "o-", ms=3, label="train loss (MSE)")
    ax.plot(ep, [float(r["test_loss"]) for r in rows], "s-", ms=3, label="test loss (MSE)")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE")
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax2 = ax.twinx()
    ax2.plot(
        ep, [float(r["test_r2"]) for r in rows], "^-", ms=3, color="tab:green", label="test R2"
    )
    ax2.set_ylabel("test R2")
    ax2.set_ylim(min(0.0, min(float(r["test_r2"]) for r in rows)), 1.0)
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], loc="center right", fontsize=8)
    ax.set_title(title or "learning curve")
    ax.grid(alpha=0.3)
    return _save(fig, path, force)


# ---------------------------------------------------------------------------------------------
def _bins(values: np.ndarray) -> np.ndarray:
    """Integer grid index of each coordinate: the rank of its (tolerance-rounded) distinct value."""
    span = float(np.ptp(values)) if len(values) else 0.0
    tol = max(span, 1.0) * 1e-3
    keys = np.round(values / tol).astype(np.int64)
    uniq = np.unique(keys)
    return np.searchsorted(uniq, keys)


def _actuator_faces(spec: dict[str, Any]) -> dict[str, np.ndarray]:
    """face -> indices of the actuators shown on it (a voxel cell may be on several faces)."""
    acts = spec["actuators"]
    out: dict[str, list[int]] = {f: [] for f in FACES}
    if all(a.get("ijk") is not None for a in acts):
        ijk = np.array([a["ijk"] for a in acts])  # (A, 3)
        lo, hi = ijk.min(0), ijk.max(0)
        for f in FACES:
            ax = "xyz".index(f[1])
            edge = hi[ax] if f[0] == "+" else lo[ax]
            out[f] = list(np.flatnonzero(ijk[:, ax] == edge))
    else:
        for i, a in enumerate(acts):
            face = a.get("face")
            if face not in NET:  # fall back to the normal's dominant axis
                n = np.asarray(a["normal"], dtype=float)
                ax = int(np.argmax(np.abs(n)))
                face = ("+" if n[ax] >= 0 else "-") + "xyz"[ax]
            out[face].append(i)
    return {f: np.asarray(v, dtype=np.int64) for f, v in out.items()}


def _face_hv(points: np.ndarray, face: str) -> tuple[np.ndarray, np.ndarray]:
    (ah, sh), (av, sv) = FACE_AXES[face]
    return sh * points[:, ah], sv * points[:, av]


def _net_axes(plt, title: str):
    fig, axes = plt.subplots(3, 4, figsize=(8, 6.4))
    for ax in axes.ravel():
        ax.axis("off")
    fig.suptitle(title)
    return fig, axes


def _finish(fig, axes_used, image, label: str):
    cbar = fig.colorbar(image, ax=axes_used, shrink=0.8)
    cbar.set_label(label)


def actuator_error_map(
    errors: np.ndarray, device_spec: dict[str, Any] | None, path, title: str = "", force=False
) -> Path:
    """errors (A,): one value per actuator, drawn on the device's layout."""
    plt = _pyplot()
    errors = np.asarray(errors, dtype=float)
    title = title or "mean absolute command error per actuator"
    kind = (device_spec or {}).get("kind")
    acts = (device_spec or {}).get("actuators") or []
    vmax = float(np.nanmax(errors)) if errors.size else 1.0
    if len(acts) != len(errors) or kind not in ("plate", "cube"):
        fig, ax = plt.subplots(figsize=(max(6, len(errors) / 12), 3))
        ax.bar(np.arange(len(errors)), errors, color="tab:blue")
        ax.set_xlabel("actuator")
        ax.set_ylabel("MAE")
        ax.set_title(title)
        return _save(fig, path, force)
    centres = np.array([a["centre"] for a in acts], dtype=float)  # (A, 3)
    centres = centres - 0.5 * (centres.min(0) + centres.max(0))
    if kind == "plate":
        h, v = _bins(centres[:, 0]), _bins(centres[:, 1])
        grid = np.full((v.max() + 1, h.max() + 1), np.nan)
        grid[v, h] = errors
        fig, ax = plt.subplots(figsize=(4.6, 4))
        im = ax.imshow(grid, origin="lower", cmap="viridis", vmin=0, vmax=vmax)
        for i in range(len(errors)):
            ax.text(
                h[i],
                v[i],
                f"{errors[i]:.3f}",
                ha="center",
                va="center",
                fontsize=6,
                color="w" if errors[i] < 0.6 * vmax else "k",
            )
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(title, fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.8).set_label("MAE")
        return _save(fig, path, force)
    # Voxel cells sit on a regular grid: place them by cell index (their centres are averages
    # over their exposed faces, which a coordinate binning would split into extra columns).
    ijk = [a.get("ijk") for a in acts]
    where = np.array(ijk, dtype=float) if all(x is not None for x in ijk) else centres
    where = where - 0.5 * (where.min(0) + where.max(0))
    fig, axes = _net_axes(plt, title)
    used, im = [], None
    for face, idx in _actuator_faces(device_spec).items():
        if len(idx) == 0:
            continue
        hc, vc = _face_hv(where[idx], face)
        h, v = _bins(hc), _bins(vc)
        grid = np.full((v.max() + 1, h.max() + 1), np.nan)
        grid[v, h] = errors[idx]
        ax = axes[NET[face]]
        im = ax.imshow(grid, origin="lower", cmap="viridis", vmin=0, vmax=vmax)
        ax.set_title(face, fontsize=8)
        used.append(ax)
    _finish(fig, used, im, "MAE")
    return _save(fig, path, force)


# ---------------------------------------------------------------------------------------------
def face_cells(
    rest: np.ndarray, errors: np.ndarray, face: str, cells: int = 30, tol: float = 1e-3
) -> np.ndarray:
    """(cells, cells) mean error of the rest-shape points on `face`, NaN where a cell is empty.

    `rest` is centred; a point is on a face when it lies within `tol` x the extent of its plane.
    """
    ax = "xyz".index(face[1])
    half = np.abs(rest).max(0)  # (3,)
    coord = rest[:, ax] if face[0] == "+" else -rest[:, ax]
    on = coord >= half[ax] - tol * max(half.max(), 1e-12) * 2
    return _bin_mean(*_face_hv(rest[on], face), errors[on], cells)


def _bin_mean(h: np.ndarray, v: np.ndarray, values: np.ndarray, cells: int) -> np.ndarray:
    """Mean value per cell of a cells x cells grid over the points' (h, v) extent.

    A cell with no point (a mesh coarser than the grid) takes the value of the point nearest to
    its centre, so the map has no holes where the surface has no node.
    """
    out = np.full((cells, cells), np.nan)
    if len(values) == 0:
        return out
    lo = np.array([h.min(), v.min()])
    span = np.maximum(np.array([h.max(), v.max()]) - lo, 1e-12)
    ij = np.clip(((np.c_[h, v] - lo) / span * cells).astype(np.int64), 0, cells - 1)  # (n, 2)
    flat = ij[:, 1] * cells + ij[:, 0]
    total = np.bincount(flat, weights=values, minlength=cells * cells)
    count = np.bincount(flat, minlength=cells * cells)
    ok = count > 0
    out.ravel()[ok] = total[ok] / count[ok]
    if not ok.all():
        from scipy.spatial import cKDTree

        cv, ch = np.divmod(np.flatnonzero(~ok), cells)
        centres = lo + (np.c_[ch, cv] + 0.5) / cells * span  # (m, 2)
        _, nearest = cKDTree(np.c_[h, v]).query(centres)
        out.ravel()[~ok] = values[nearest]
    return out


def point_error_map(
    rest: np.ndarray,
    errors: np.ndarray,
    device_spec: dict[str, Any] | None,
    path,
    cells: int = 30,
    title: str = "",
    unit: str = "",
    force: bool = False,
) -> Path:
    """rest (n, 3) rest positions of the surface points; errors (n,) mean error of each point."""
    plt = _pyplot()
    rest = np.asarray(rest, dtype=float)
    rest = rest - 0.5 * (rest.min(0) + rest.max(0))
    errors = np.asarray(errors, dtype=float)
    title = title or f"reproduction error ({cells}x{cells} cells per face)"
    label = f"mean point error{f' ({unit})' if unit else ''}"
    vmax = float(np.nanmax(errors)) if errors.size else 1.0
    if (device_spec or {}).get("kind") != "cube":
        grid = _bin_mean(rest[:, 0], rest[:, 1], errors, cells)
        fig, ax = plt.subplots(figsize=(4.6, 4))
        im = ax.imshow(grid, origin="lower", cmap="viridis", vmin=0, vmax=vmax)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(title, fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.8).set_label(label)
        return _save(fig, path, force)
    fig, axes = _net_axes(plt, title)
    used, im = [], None
    for face in FACES:
        ax = axes[NET[face]]
        im = ax.imshow(
            face_cells(rest, errors, face, cells), origin="lower", cmap="viridis", vmin=0, vmax=vmax
        )
        ax.set_title(face, fontsize=8)
        used.append(ax)
    _finish(fig, used, im, label)
    return _save(fig, path, force)


# ---------------------------------------------------------------------------------------------
def compare_bars(rows: list[dict[str, Any]], path, force: bool = False) -> Path:
    """rows: {"label", "r2_mean", "r2_std"}; one bar per run, error bars = std over repeats."""
    plt = _pyplot()
    labels = [r["label"] for r in rows]
    mean = np.array([r["r2_mean"] for r in rows], dtype=float)
    std = np.nan_to_num(np.array([r.get("r2_std", 0.0) for r in rows], dtype=float))
    fig, ax = plt.subplots(figsize=(max(4, 0.9 * len(rows) + 1.5), 3.6))
    bars = ax.bar(np.arange(len(rows)), mean, yerr=std, capsize=3, color="tab:blue")
    for b, m in zip(bars, mean, strict=True):
        ax.text(
            b.get_x() + b.get_width() / 2,
            max(m, 0),
            f"{m:.4f}",
            ha="center",
            va="bottom",
            fontsize=7,
        )
    ax.set_xticks(np.arange(len(rows)), labels, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("test R2")
    ax.set_ylim(min(0.0, float(np.min(mean - std)) if len(mean) else 0.0), 1.05)
    ax.grid(axis="y", alpha=0.3)
    ax.set_title("test R2 by model (mean and std over repeats)")
    return _save(fig, path, force)


def compare_curves(curves: list[dict[str, Any]], path, force: bool = False) -> Path:
    """curves: {"label", "minutes", "r2"} per run and repeat; test R2 against training minutes."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    colours: dict[str, Any] = {}
    for c in curves:
        first = c["label"] not in colours
        if first:
            colours[c["label"]] = f"C{len(colours) % 10}"
        ax.plot(
            c["minutes"],
            c["r2"],
            "o-",
            ms=2.5,
            lw=1.2,
            color=colours[c["label"]],
            label=c["label"] if first else None,  # repeats share their run's colour and label
        )
    lo = min((min(c["r2"]) for c in curves), default=0.0)
    ax.set_ylim(max(-0.5, min(0.0, lo)), 1.0)
    ax.set_xlabel("training minutes (evaluation excluded)")
    ax.set_ylabel("test R2")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title("test R2 against training time")
    return _save(fig, path, force)
