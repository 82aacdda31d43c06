"""Linear elasticity with 20-node serendipity hexahedra (HexS2), assembled fast, solved for many loads.

Shared by the pneumatic and ionic builders. scikit-fem supplies the mesh, the element, the
quadrature and the basis-function gradients; the element stiffness matrices are formed here with
one vectorised einsum per chunk of elements (scikit-fem's generic form assembly loops over the
60 x 60 local DOF pairs in Python: ~6x slower for HexS2). Materials may differ per element
(laminates). DOFs are node-major: DOF 3*node + c is component c of scalar DOF `node` (vertices
first, then edge midpoints, scikit-fem's order), the layout `ndsolve.NDCholesky` expects.

    basis = hexs2_basis(mesh)                          # scalar ElementHexS2 basis, 3x3x3 Gauss
    K = stiffness(basis, lam, mu, hexs2_basis(mesh, INTORDER_VOL))  # lam, mu: (n_elems,)
    F = eigenstrain_loads(basis, lam, mu, eps, groups) # eigenstrain per element, one column per group
    F = pressure_loads(mesh, facets, group_of_facet, n)  # unit pressure on facet groups
    fixed = dofs_in_box(basis, lo, hi)                 # a clamp (vertices and edge midpoints)
    U, stats = mirror_solve(K, F, basis, planes, fixed, axes)  # per parity class
    disp = mirror_expand(U, basis.doflocs.T, points, source, reflect, axes)  # whole device

The devices are mirror-symmetric, so the mesh is only the part with x_d <= 0 for each mirror
axis d (an octant of a cube, a quadrant of a plate) and each parity class is solved there:
2^k factorisations of a 2^k times smaller problem, ~2^k times less work for k mirror planes.
motion_stats and relative_change give the figures of the manifest (bulge, convergence).
"""

from __future__ import annotations

import itertools

import numpy as np
import scipy.sparse as sp
import skfem

from smnet_cli.sim.ndsolve import NDCholesky, nested_dissection

# 3x3x3 Gauss points (exact for the stiffness of box-shaped HexS2 elements); 2x2x2 for the
# volumetric term only (see stiffness); 2x2x2 for everything would admit hourglass modes.
INTORDER = 4
INTORDER_VOL = 3


def lame(E: float, nu: float) -> tuple[float, float]:
    """Lame parameters (lambda, mu) of an isotropic material."""
    return E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))


def hexs2_basis(mesh: skfem.MeshHex, intorder: int = INTORDER) -> skfem.CellBasis:
    """The scalar HexS2 basis; its DOFs are the mesh vertices then the edge midpoints."""
    return skfem.Basis(mesh, skfem.ElementHexS2(), intorder=intorder)


def dofs_in_box(basis: skfem.CellBasis, lo, hi) -> np.ndarray:
    """Scalar DOFs (vertices and edge midpoints) inside the closed box [lo, hi]: a clamp."""
    p = basis.doflocs  # (3, N)
    tol = 1e-9 * float(np.ptp(p, axis=1).max())
    lo = np.asarray(lo, dtype=float)[:, None] - tol
    hi = np.asarray(hi, dtype=float)[:, None] + tol
    return np.flatnonzero(((p >= lo) & (p <= hi)).all(axis=0))


def _grads(basis: skfem.CellBasis, sel) -> np.ndarray:
    """(n_sel, n_qp, 20, 3) gradients of the 20 shape functions at the quadrature points."""
    g = np.stack([basis.basis[a][0].grad[:, sel] for a in range(len(basis.basis))])  # (20,3,e,q)
    return np.transpose(g, (2, 3, 0, 1))


def _vector_dofs(basis: skfem.CellBasis, sel: slice) -> np.ndarray:
    """(n_sel, 60) node-major vector DOFs of the elements, local order (shape function, component)."""
    ed = basis.element_dofs[:, sel].T  # (e, 20)
    return (3 * ed[:, :, None] + np.arange(3)).reshape(ed.shape[0], -1)


def stiffness(
    basis: skfem.CellBasis,
    lam: np.ndarray,
    mu: np.ndarray,
    vol_basis: skfem.CellBasis | None = None,
    chunk: int = 1500,
) -> sp.csr_matrix:
    """(3N, 3N) stiffness matrix; lam, mu (n_elems,) per element.

    Selective reduced integration: the shear (mu) part on `basis` (3x3x3 Gauss), the volumetric
    (lam) part on `vol_basis` (2x2x2 Gauss, default: `basis`). Full integration of the lam term
    locks nearly incompressible solids (Sylgard, nu = 0.48: the walls came out ~20% too stiff at
    2 elements per chamber); reducing only that term leaves no hourglass modes.
    """
    K = _stiffness_part(basis, 0.0, mu, chunk)
    return (K + _stiffness_part(vol_basis or basis, lam, 0.0, chunk)).tocsr()


def _stiffness_part(basis: skfem.CellBasis, lam, mu, chunk: int) -> sp.csr_matrix:
    nel = basis.mesh.t.shape[1]
    lam = np.broadcast_to(np.asarray(lam, dtype=np.float64), (nel,))
    mu = np.broadcast_to(np.asarray(mu, dtype=np.float64), (nel,))
    rows, cols, vals = [], [], []
    for s in range(0, nel, chunk):
        sel = slice(s, min(s + chunk, nel))
        G = _grads(basis, sel)  # (e, q, 20, 3)
        dx = basis.dx[sel]  # (e, q)
        # K[a i, b j] = int lam G_ai G_bj + mu (G_aj G_bi + delta_ij G_a . G_b)
        A = np.einsum("eq,eqai,eqbj->eaibj", dx, G, G, optimize=True)  # (e, 20, 3, 20, 3)
        Ke = lam[sel, None, None, None, None] * A + mu[sel, None, None, None, None] * np.transpose(
            A, (0, 1, 4, 3, 2)
        )
        GG = np.einsum("eaibi->eab", A)  # (e, 20, 20) int G_a . G_b
        for i in range(3):
            Ke[:, :, i, :, i] += mu[sel, None, None] * GG
        d = _vector_dofs(basis, sel)  # (e, 60)
        rows.append(np.repeat(d, 60, axis=1).ravel())
        cols.append(np.tile(d, (1, 60)).ravel())
        vals.append(Ke.reshape(-1))
    n = 3 * basis.N
    K = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), (n, n))
    return K.tocsr()


def eigenstrain_loads(
    basis: skfem.CellBasis,
    lam: np.ndarray,
    mu: np.ndarray,
    eps: np.ndarray,
    groups: list[np.ndarray],
) -> np.ndarray:
    """(3N, len(groups)) loads of eigenstrains: column g = int_{elements of g} eps(v) : C eps*.

    eps (n_elems, 3, 3) is each element's (constant) eigenstrain per unit command; groups are the
    element indices actuated by each command.
    """
    nel = basis.mesh.t.shape[1]
    lam = np.broadcast_to(np.asarray(lam, dtype=np.float64), (nel,))
    mu = np.broadcast_to(np.asarray(mu, dtype=np.float64), (nel,))
    eye = np.eye(3)
    sig = lam[:, None, None] * np.trace(eps, axis1=1, axis2=2)[:, None, None] * eye
    sig = sig + 2 * mu[:, None, None] * eps  # (e, 3, 3) eigenstress C : eps*
    used = np.unique(np.concatenate(groups)) if groups else np.zeros(0, np.int64)
    local = np.zeros((nel, 60))
    for s in range(0, len(used), 1500):
        el = used[s : s + 1500]
        G = _grads(basis, el)  # (e, q, 20, 3)
        local[el] = np.einsum("eq,eqak,eik->eai", basis.dx[el], G, sig[el]).reshape(len(el), 60)
    dofs = _vector_dofs(basis, slice(None))  # (E, 60)
    F = np.zeros((3 * basis.N, len(groups)))
    for g, el in enumerate(groups):
        F[:, g] = np.bincount(dofs[el].ravel(), local[el].ravel(), minlength=3 * basis.N)
    return F


def pressure_loads(
    mesh: skfem.MeshHex, facets: np.ndarray, group_of_facet: np.ndarray, n_groups: int
) -> np.ndarray:
    """(3N, n_groups) loads of a unit pressure (1 Pa) on the given boundary facets.

    The traction on a wall is -p n (n the solid's outward normal, pointing into the cavity), so
    a positive pressure pushes the walls away from the cavity. group_of_facet (n_facets,) names
    the command (column) each facet belongs to.
    """
    fb = skfem.FacetBasis(mesh, skfem.ElementHexS2(), facets=facets, intorder=INTORDER)
    phi = np.stack([np.asarray(fb.basis[a][0]) for a in range(20)])  # (20, f, q)
    n = np.asarray(fb.normals)  # (3, f, q)
    local = -np.einsum("fq,afq,ifq->fai", fb.dx, phi, n).reshape(len(facets), 60)
    ed = fb.element_dofs.T  # (f, 20)
    dofs = (3 * ed[:, :, None] + np.arange(3)).reshape(len(facets), 60)
    N = fb.N
    cols = np.repeat(np.asarray(group_of_facet), 60)
    F = sp.coo_matrix((local.ravel(), (dofs.ravel(), cols)), (3 * N, n_groups))
    return F.toarray()


def parities(axes) -> list[tuple[int, ...]]:
    """The 2^len(axes) parity classes (+1 symmetric, -1 antisymmetric about each plane)."""
    return list(itertools.product((1, -1), repeat=len(axes)))


def mirror_solve(
    K: sp.spmatrix, F: np.ndarray, basis: skfem.CellBasis, planes, fixed_nodes, axes
) -> tuple[dict[tuple[int, ...], np.ndarray], dict]:
    """Solve on a mirror-symmetric device's fundamental domain, once per parity class.

    The device (geometry, materials, supports) is symmetric under x_d -> -x_d for d in `axes`;
    the mesh is its part with x_d <= 0, the symmetry plane x_d = 0 being its face. Any load
    splits into parity classes; the class p solution lives on the domain with, on each plane,
    u_d = 0 (p_d = +1, symmetric) or the two in-plane components = 0 (p_d = -1). F holds loads
    that lie inside the domain (none on the planes); each class gets F / 2^len(axes), its share
    (see mirror_expand). Factor cost falls ~2^len(axes)-fold per class (~n^2 for 3D meshes).
    Returns {p: U (3N, m)} and solver statistics.
    """
    import time

    t0 = time.perf_counter()
    nd = nested_dissection(basis.doflocs.T, planes, leaf=48)
    pts = basis.doflocs  # (3, N)
    tol = 1e-9 * float(np.ptp(pts, axis=1).max())
    base = (3 * np.asarray(fixed_nodes, dtype=np.int64)[:, None] + np.arange(3)).ravel()
    out, stats = {}, {"unknowns": [], "factor_entries": 0, "factor_gflop": 0.0}
    for p in parities(axes):
        fixed = [base]
        for d, sign in zip(axes, p, strict=True):
            on = np.flatnonzero(np.abs(pts[d]) <= tol)
            comps = [d] if sign > 0 else [c for c in range(3) if c != d]
            fixed.append((3 * on[:, None] + np.array(comps)).ravel())
        fixed = np.unique(np.concatenate(fixed))
        chol = NDCholesky(K, nd, fixed)
        out[p] = chol.solve(F / 2 ** len(axes))
        stats["unknowns"].append(int(K.shape[0] - len(fixed)))
        stats["factor_entries"] = max(stats["factor_entries"], chol.factor_entries)
        stats["factor_gflop"] += 2 * chol.flops / 1e9
    stats["factor_gflop"] = round(stats["factor_gflop"], 1)
    stats["solve_seconds"] = round(time.perf_counter() - t0, 2)
    return out, stats


def mirror_expand(
    U: dict[tuple[int, ...], np.ndarray],
    domain_points: np.ndarray,
    points: np.ndarray,
    source: np.ndarray,
    reflect: np.ndarray,
    axes,
) -> np.ndarray:
    """Displacements of the whole device at `points` from mirror_solve's parity solutions.

    domain_points (N, 3): the domain's scalar-DOF positions (U's nodes); points (n, 3): where
    to evaluate (anywhere in the device; each is reflected into the domain, where a DOF must
    sit); source (A,): the domain load column of each actuator; reflect (A, len(axes)) bool: the
    reflections mapping the actuator onto its domain load. Returns (A, n, 3):

        u_a(x) = sum_p chi_p(g_a) chi_p(h) R_h v_p(R_h x),  h: x's reflection into the domain
    """
    axes = list(axes)
    h = points[:, axes] > 0  # (n, k) reflections of each point into the domain
    q = points.copy()
    q[:, axes] = -np.abs(q[:, axes])
    key = lambda p: [tuple(r) for r in np.round(p / 1e-7).astype(np.int64)]  # noqa: E731
    where = {k: i for i, k in enumerate(key(domain_points))}
    node = np.array([where[k] for k in key(q)], dtype=np.int64)  # (n,)
    R = np.ones((len(points), 3))
    R[:, axes] = np.where(h, -1.0, 1.0)  # (n, 3) diagonal of R_h
    out = np.zeros((len(source), len(points), 3))
    for p in parities(axes):
        ps = np.array(p)
        chi_h = np.prod(np.where(h, ps, 1), axis=1)  # (n,)
        chi_g = np.prod(np.where(reflect, ps, 1), axis=1)  # (A,)
        v = U[p].reshape(-1, 3, U[p].shape[1])[node]  # (n, 3, m)
        v = np.transpose(v, (2, 0, 1))[source]  # (A, n, 3)
        out += chi_g[:, None, None] * (chi_h[:, None] * R)[None] * v
    return out


def motion_stats(rest: np.ndarray, disp: np.ndarray, size: float, seed: int = 0) -> dict:
    """How far the surface moves (metres and fraction of `size`), disp (A, n, 3) per unit command.

    rms: the exact root-mean-square node motion under commands uniform in [-1, 1] (variance 1/3);
    mean/peak: over 64 seeded random command vectors.
    """
    A = disp.shape[0]
    peak1 = np.linalg.norm(disp, axis=2).max(axis=1)  # (A,)
    rms = float(np.sqrt((disp.astype(np.float64) ** 2).sum() / 3 / disp.shape[1]))
    c = np.random.default_rng(seed).uniform(-1, 1, size=(64, A))
    d = np.linalg.norm((c @ disp.reshape(A, -1)).reshape(64, -1, 3), axis=2)  # (64, n)
    mean, peak = float(d.mean()), float(d.max(axis=1).mean())
    r = lambda x: float(f"{x:.5g}")  # noqa: E731
    return {
        "single_actuator_peak_m": {
            "min": r(peak1.min()),
            "mean": r(peak1.mean()),
            "max": r(peak1.max()),
        },
        "random_uniform_rms_motion_m": r(rms),
        "random_uniform_mean_motion_m": r(mean),
        "random_uniform_peak_motion_m": r(peak),
        "random_uniform_mean_motion_fraction": round(mean / size, 4),
        "random_uniform_peak_motion_fraction": round(peak / size, 4),
        "single_actuator_peak_fraction_mean": round(float(peak1.mean()) / size, 4),
    }


def relative_change(
    rest_a: np.ndarray, disp_a: np.ndarray, rest_b: np.ndarray, disp_b: np.ndarray
) -> dict:
    """Surface response of mesh a against the reference mesh b at the nodes they share.

    Returns the relative L2 difference over all shared nodes and actuators, the worst single
    actuator's, the best single factor s scaling a onto b (amplitude_ratio) with the relative
    difference left after it (shape_change_after_amplitude), and how many nodes were compared.
    """
    key = lambda p: [tuple(x) for x in np.round(p / 1e-7).astype(np.int64)]  # noqa: E731
    where_b = {k: i for i, k in enumerate(key(rest_b))}
    pairs = [(i, where_b[k]) for i, k in enumerate(key(rest_a)) if k in where_b]
    ia, ib = (np.array(x, dtype=np.int64) for x in zip(*pairs, strict=True))
    da, db = disp_a[:, ia].astype(np.float64), disp_b[:, ib].astype(np.float64)  # (A, n, 3)
    per = np.linalg.norm((da - db).reshape(len(da), -1), axis=1) / np.maximum(
        np.linalg.norm(db.reshape(len(db), -1), axis=1), 1e-30
    )
    total = float(np.linalg.norm(da - db) / np.linalg.norm(db))
    # split the change into one overall amplitude factor and what is left (the shape); the
    # amplitude is what the command scale calibrates anyway
    amp = float((da * db).sum() / (da * da).sum())
    shape = float(np.linalg.norm(amp * da - db) / np.linalg.norm(db))
    return {
        "relative_l2_change": round(total, 5),
        "worst_actuator_relative_l2_change": round(float(per.max()), 5),
        "amplitude_ratio": round(amp, 5),
        "shape_change_after_amplitude": round(shape, 5),
        "compared_nodes": int(len(ia)),
    }
