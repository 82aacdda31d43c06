"""The ionic devices' response bases: trilayer bending pixels as linear elasticity (scikit-fem).

The devices (paper, Methods, and Wang et al. 2023): PPy / PVDF / PPy trilayer plates (20 / 110 /
20 um; E = 2 / 2.45 GPa, nu = 0.25) carrying a 6 x 6 array of square pixels, side : gap = 10 : 1.
A voltage makes one PPy electrode swell and the other shrink, so the pixel bends. As in the
paper, swelling is modelled as an expansion (thermal-expansion surrogate, alpha = 0.05 for PPy):
a unit command on a pixel is an isotropic in-plane eigenstrain +ALPHA*SCALE in the pixel's outer
(ionic3d; top, +z, for ionic2d) PPy layer and -ALPHA*SCALE in the other, so +1 bulges the pixel
outward (+z) and -1 is its mirror. The gaps between pixels are passive trilayer.

    ionic3d: six plates form a 0.06 m cube (outer faces at +-0.03 m, the plate inside); where two
             plates meet, the 150 um x 150 um strip along the edge is passive (PVDF stiffness);
             "8 vertices fixed" clamps the 150 um corner block at each vertex (a point support
             carries no load in 3D elasticity). Pixels: face*36 + row*6 + col, the catalogue's
             in-face axes. Surface: outer-face vertices.
    ionic2d: one 0.06 m plate in the xy plane, mid-plane at z = 0; "centre point fixed" clamps the
             passive gap crossing at the centre (a 0.91 mm square, through the thickness): a
             fixed point or line would leave rotations free. Pixels: row*6 + col (row along +y,
             col along +x). Surface: the mid-plane nodes (HexS2 edge midpoints at z = 0).

Mesh: structured hex grid, one HexS2 (20-node serendipity) element per layer through the
thickness; in plane, each pixel's active part split into `level` elements, each gap half one
element (in-plane : thickness aspect up to ~110 : 1; quadratic elements represent pure bending
exactly, the convergence check measures the rest). Solved on the x, y (, z) <= 0 part by mirror
symmetry (elastic.mirror_solve). Linear surrogate of a nonlinear device (real trilayers bend
with large rotations, their electro-chemo-mechanics is neither linear nor instantaneous).
SCALE is chosen so that random commands bend the surface by ~7% of the edge at their peak (the
paper's scans; one pixel at +1 alone: ~1.3 mm in either device), a scale rather than a voltage.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import skfem

from smnet_cli.devices.catalog import EDGE, FACE_AXES, FACE_NORMALS, FACES, PITCH, N, pixel_centre
from smnet_cli.sim import elastic
from smnet_cli.sim import mesh as M
from smnet_cli.solver.forward import ForwardModel

T_PPY, T_PVDF = 20e-6, 110e-6
THICK = 2 * T_PPY + T_PVDF  # 150 um
E_PPY, E_PVDF, NU = 2.0e9, 2.45e9, 0.25
ALPHA = 0.05  # PPy expansion per unit "temperature" (the paper's surrogate)
GAP = PITCH / 11  # side : gap = 10 : 1
LEVEL = 4  # ionic3d: elements across a pixel's active part, shipped solve
SAMPLE_LEVEL = 2  # ionic3d surface nodes: the active lines of this grid (a subset of LEVEL's)
LEVEL_2D, SAMPLE_LEVEL_2D = 8, 4  # ionic2d: the same (a plate is cheap to refine)
# surrogate temperature per unit command: PPy strain ALPHA * SCALE = 0.9% (cube) / 0.3% (plate);
# the free plate hinged at its centre swings far more per unit strain than the corner-held cube
SCALE = {"ionic3d": 0.18, "ionic2d": 0.06}


def pixel_breaks(level: int) -> tuple[list[float], list[int]]:
    """Breaks and element counts along one in-plane axis: [gap/2 | level | gap/2] per pixel."""
    breaks, counts = [], []
    for k in range(N):
        b = -EDGE / 2 + k * PITCH
        breaks += [b, b + GAP / 2, b + PITCH - GAP / 2]
        counts += [1, level, 1]
    return breaks + [EDGE / 2], counts


def cube_coords(level: int = LEVEL) -> np.ndarray:
    """1-D coordinates of the cube: the pixel grid plus the three layer lines at both ends."""
    breaks, counts = pixel_breaks(level)
    h = EDGE / 2
    inner = [-h + T_PPY, -h + T_PPY + T_PVDF, -h + THICK]
    breaks = [breaks[0], *inner, *breaks[1:-1], *(-np.array(inner[::-1])), breaks[-1]]
    counts = [1, 1, 1, 1, *counts[1:-1], 1, 1, 1, 1]
    return M.graded_coords(breaks, counts)


def plate_coords(level: int = LEVEL) -> tuple[np.ndarray, np.ndarray]:
    """1-D in-plane and through-thickness coordinates of the ionic2d plate."""
    breaks, counts = pixel_breaks(level)
    zs = np.array([-THICK / 2, -THICK / 2 + T_PPY, THICK / 2 - T_PPY, THICK / 2])
    return M.graded_coords(breaks, counts), zs


def _laminate(depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Young's modulus and eigenstrain sign (+1 outer PPy, -1 inner PPy, 0 PVDF) by depth."""
    outer, inner = depth < T_PPY, depth > T_PPY + T_PVDF
    E = np.where(outer | inner, E_PPY, E_PVDF)
    return E, np.where(outer, 1.0, np.where(inner, -1.0, 0.0))


def _active(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel index along an in-plane axis and whether u is in the pixel's active (non-gap) part."""
    k = np.clip(np.floor((u + EDGE / 2) / PITCH).astype(np.int64), 0, N - 1)
    off = u + EDGE / 2 - (k + 0.5) * PITCH
    return k, np.abs(off) < (PITCH - GAP) / 2


def _problem_3d(level: int):
    """Octant mesh of the ionic cube, per-element E, eigenstrain (per unit strain), pixel groups."""
    xs = cube_coords(level)
    xs = xs[xs <= 1e-12]
    mesh = M.box_mesh(xs, xs, xs)
    c = M.element_centres(mesh)  # (E, 3)
    in_plate = np.abs(c) > EDGE / 2 - THICK  # (E, 3) in the plate of face -x, -y, -z
    mesh = mesh.remove_elements(np.flatnonzero(~in_plate.any(axis=1)))
    c = M.element_centres(mesh)
    in_plate = np.abs(c) > EDGE / 2 - THICK
    single = in_plate.sum(axis=1) == 1  # plate elements; the rest are edge/corner junctions
    E = np.full(len(c), E_PVDF)
    eps = np.zeros((len(c), 3, 3))
    group = np.full(len(c), -1)
    pixels = octant_pixels()
    for d in range(3):
        face = "-" + "xyz"[d]
        sel = np.flatnonzero(single & in_plate[:, d])
        Ed, sign = _laminate(EDGE / 2 - np.abs(c[sel, d]))
        E[sel] = Ed
        u, v = (np.array(a) for a in FACE_AXES[face])
        col, ok_u = _active(c[sel] @ u)
        row, ok_v = _active(c[sel] @ v)
        act = ok_u & ok_v & (sign != 0)
        n = np.array(FACE_NORMALS[face])
        eps[sel[act]] = sign[act, None, None] * (np.eye(3) - np.outer(n, n))
        index = {(face, r, k): i for i, (face_, r, k) in enumerate(pixels) if face_ == face}
        group[sel[act]] = [index[(face, r, k)] for r, k in zip(row[act], col[act], strict=True)]
    clamp = ([-EDGE / 2] * 3, [-EDGE / 2 + THICK] * 3)  # the corner block, as a box
    return mesh, [xs, xs, xs], E, eps, group, len(pixels), clamp


def octant_pixels() -> list[tuple[str, int, int]]:
    """The 27 pixels of faces -x, -y, -z inside the x, y, z <= 0 octant (one per mirror orbit)."""
    out = []
    for face in ("-x", "-y", "-z"):
        for row in range(N):
            for col in range(N):
                if np.all(pixel_centre(face, row, col) < 0):
                    out.append((face, row, col))
    return out


def _problem_2d(level: int):
    """Quadrant (x, y <= 0) mesh of the plate, per-element E, eigenstrain, pixel groups."""
    xs, zs = plate_coords(level)
    xs = xs[xs <= 1e-12]
    mesh = M.box_mesh(xs, xs, zs)
    c = M.element_centres(mesh)
    E, sign = _laminate(THICK / 2 - c[:, 2])  # depth from the top (+z) face
    col, ok_x = _active(c[:, 0])
    row, ok_y = _active(c[:, 1])
    act = ok_x & ok_y & (sign != 0)
    eps = np.zeros((len(c), 3, 3))
    eps[act] = sign[act, None, None] * np.diag([1.0, 1.0, 0.0])
    group = np.where(act, row * (N // 2) + col, -1)  # quadrant pixels, row-major
    clamp = ([-GAP / 2, -GAP / 2, -THICK], [0.0, 0.0, THICK])  # the central gap square
    return mesh, [xs, xs, zs], E, eps, group, (N // 2) ** 2, clamp


def _solve(problem, axes) -> tuple[skfem.CellBasis, dict, dict]:
    mesh, planes, E, eps, group, n_groups, clamp = problem
    basis = elastic.hexs2_basis(mesh)
    fixed = elastic.dofs_in_box(basis, *clamp)
    lam, mu = elastic.lame(E, NU)
    K = elastic.stiffness(basis, lam, mu, elastic.hexs2_basis(mesh, elastic.INTORDER_VOL))
    groups = [np.flatnonzero(group == g) for g in range(n_groups)]
    F = elastic.eigenstrain_loads(basis, lam, mu, eps, groups)  # per unit eigenstrain
    U, stats = elastic.mirror_solve(K, F, basis, planes, fixed, axes)
    stats.update(elements_domain=int(mesh.t.shape[1]), hexs2_nodes_domain=int(basis.N))
    return basis, U, stats


def active_lines(level: int) -> np.ndarray:
    """In-plane lines on each pixel's active part (its borders included) and the plate edges."""
    a = np.arange(level + 1) * (PITCH - GAP) / level
    lines = [-EDGE / 2 + k * PITCH + GAP / 2 + a for k in range(N)]
    return np.concatenate([[-EDGE / 2], *lines, [EDGE / 2]])


def surface_points_3d(sample_level: int) -> np.ndarray:
    """(n, 3) outer-face vertices on the cube edges and the pixels' active lines, lexicographic.

    The layer lines near the edges (20-150 um from them) and the gap centres are left out: they
    add nodes, not information, to a 5 MB basis.
    """
    xs = active_lines(sample_level)
    g = np.stack(np.meshgrid(xs, xs, xs, indexing="ij"), axis=-1).reshape(-1, 3)
    return g[np.any(np.isclose(np.abs(g), EDGE / 2, rtol=0, atol=1e-12), axis=1)]


def surface_points_2d(level: int) -> np.ndarray:
    """(n, 3) mid-plane (z = 0) nodes at every in-plane vertex, ordered by (x, y)."""
    xs, _ = plate_coords(level)
    g = np.stack(np.meshgrid(xs, xs, indexing="ij"), axis=-1).reshape(-1, 2)
    return np.column_stack([g, np.zeros(len(g))])


def responses_3d(level: int = LEVEL, sample_level: int | None = SAMPLE_LEVEL) -> dict[str, Any]:
    """ionic3d surface displacements per unit eigenstrain (216 pixels) and statistics."""
    sample_level = sample_level or level
    if level % sample_level:
        raise ValueError(f"sample_level {sample_level} does not divide level {level}")
    basis, U, stats = _solve(_problem_3d(level), (0, 1, 2))
    pixels = octant_pixels()
    where = {
        tuple(np.round(pixel_centre(*p) / 1e-7).astype(np.int64)): i for i, p in enumerate(pixels)
    }
    centres = np.array([pixel_centre(f, r, c) for f in FACES for r in range(N) for c in range(N)])
    reflect = centres > 0  # (216, 3)
    source = np.array([where[tuple(k)] for k in np.round(-np.abs(centres) / 1e-7).astype(np.int64)])
    rest = surface_points_3d(sample_level)
    disp = elastic.mirror_expand(U, basis.doflocs.T, rest, source, reflect, (0, 1, 2))
    return {"rest": rest, "disp": disp, **stats}


def responses_2d(level: int = LEVEL_2D, sample_level: int | None = None) -> dict[str, Any]:
    """ionic2d mid-plane displacements per unit eigenstrain (36 pixels) and statistics.

    Sampled at the in-plane vertices of the `sample_level` grid (default: `level`).
    """
    sample_level = sample_level or level
    if level % sample_level:
        raise ValueError(f"sample_level {sample_level} does not divide level {level}")
    basis, U, stats = _solve(_problem_2d(level), (0, 1))
    rc = np.array([(r, c) for r in range(N) for c in range(N)])  # (36, 2) row, col
    reflect = rc[:, ::-1] > N // 2 - 1  # (36, 2): x (col), y (row)
    m = np.where(rc > N // 2 - 1, N - 1 - rc, rc)
    source = m[:, 0] * (N // 2) + m[:, 1]
    rest = surface_points_2d(sample_level)
    disp = elastic.mirror_expand(U, basis.doflocs.T, rest, source, reflect, (0, 1))
    return {"rest": rest, "disp": disp, **stats}


def _info(name: str, level: int, check: dict | None, fine: dict, rest, disp, scale) -> dict:
    cube = name == "ionic3d"
    info: dict[str, Any] = {
        "device": name,
        "mesh": (
            f"structured hex, {'six plates of a 0.06 m cube' if cube else 'one 0.06 m plate'}, "
            f"one element per layer through the thickness, per pixel and in-plane axis [gap/2 | "
            f"{level} elements | gap/2]; solved on the {'octant' if cube else 'quadrant'} by "
            f"mirror symmetry ({fine['elements_domain']} elements, {fine['hexs2_nodes_domain']} "
            "HexS2 nodes)"
        ),
        "element": "ElementHexS2 (20-node serendipity); 3x3x3 Gauss shear, 2x2x2 volumetric",
        "solver": f"linear elasticity; {2 ** (3 if cube else 2)} parity classes, each a "
        "nested-dissection multifrontal Cholesky factorised once, all loads solved together",
        "solver_stats": {
            k: fine[k] for k in ("unknowns", "factor_entries", "factor_gflop", "solve_seconds")
        },
        "material": {
            "PPy": {"E": E_PPY, "nu": NU, "thickness_m": T_PPY, "alpha": ALPHA},
            "PVDF": {"E": E_PVDF, "nu": NU, "thickness_m": T_PVDF},
        },
        "geometry": {
            "size_m": EDGE,
            "pixel_pitch_m": PITCH,
            "gap_m": round(GAP, 9),
            "thickness_m": round(THICK, 9),
        },
        "boundary": "8 vertices fixed: the 150 um corner block clamped at each"
        if cube
        else f"centre fixed: the {GAP:.2e} m central gap square clamped through the thickness",
        "command_scale": {
            "surrogate_temperature_per_unit_command": scale,
            "ppy_strain_per_unit_command": ALPHA * scale,
            "chosen_for": "random uniform commands bend the surface ~7% of the size at their peak",
        },
        "surface_nodes": int(len(rest)),
        "surface": "outer-face vertices" if cube else "mid-plane (z = 0) nodes",
        "surrogate": "linear small-strain model of a nonlinear device (expansion as voltage)",
    }
    info.update(elastic.motion_stats(rest, disp, EDGE))
    if check is not None:
        info["convergence"] = check
    return info


def _model(name: str, rest, disp, info) -> ForwardModel:
    meta = {"device": name, "command_range": [-1.0, 1.0], "length_unit": "m", **info}
    return ForwardModel(rest=rest.astype(np.float32), basis=disp.astype(np.float32), meta=meta)


def _build(name, responses, level, check_level, sample_level, scale, compared_at):
    """Solve at `level`, scale to the unit command, and check against `check_level`."""
    fine = responses(level, sample_level)
    disp = fine["disp"] * ALPHA * scale
    check = None
    if check_level:
        coarse = responses(
            check_level, sample_level if sample_level % check_level == 0 else check_level
        )
        check = {
            "levels_elements_per_pixel": [check_level, level],
            **elastic.relative_change(coarse["rest"], coarse["disp"], fine["rest"], fine["disp"]),
            "compared_at": compared_at,
            "coarse_seconds": coarse["solve_seconds"],
        }
    info = _info(name, level, check, fine, fine["rest"], disp, scale)
    return _model(name, fine["rest"], disp, info), info


def build_ionic3d(
    level: int = LEVEL,
    check_level: int | None = SAMPLE_LEVEL,
    sample_level: int = SAMPLE_LEVEL,
    scale: float = SCALE["ionic3d"],
) -> tuple[ForwardModel, dict[str, Any]]:
    """The shipped ionic3d basis (216 x surface nodes) and its info, with a convergence check."""
    where = "the shipped surface nodes present in both meshes, all 216 pixels"
    return _build("ionic3d", responses_3d, level, check_level, sample_level, scale, where)


def build_ionic2d(
    level: int = LEVEL_2D,
    check_level: int | None = SAMPLE_LEVEL_2D,
    sample_level: int = SAMPLE_LEVEL_2D,
    scale: float = SCALE["ionic2d"],
) -> tuple[ForwardModel, dict[str, Any]]:
    """The shipped ionic2d basis (36 x mid-plane nodes) and its info, with a convergence check."""
    where = "the shipped mid-plane nodes present in both meshes, all 36 pixels"
    return _build("ionic2d", responses_2d, level, check_level, sample_level, scale, where)
