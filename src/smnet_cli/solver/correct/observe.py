"""What one rescan says about the device: the scan registered onto the model, read at its nodes.

A scan of the actuated device sits in whatever pose the scanner saw it in, misses a face or a
patch, and carries noise and strays. `observe` drops the far strays, registers the scan rigidly
onto the forward model's shape at the applied commands (the shape the last step placed on the
target), and reads, for every model node the scan covers, how far the surface lies along the
node's normal from where the model put it: the only component a surface scan measures.

Those offsets are noisy (a scanner's noise is the size of a pneumatic cube's model error) and
miss what the scanner did not see. So they are explained, in least squares, by the model's own
responses and a small rigid motion: the apparent commands `beta`, those at which the ideal model
best reproduces the scan (ridge-regularised towards the applied commands, +-PRIOR, the noise
estimated from the fit), each point read against the surface its nearest nodes span. What no
response makes (a nonlinear device's own shapes) is kept per face, pooled over nearby nodes,
only where it stands out of the noise (`shrink`): added whole, the leftover put the scanner's
noise into the measured shape. numpy + scipy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from smnet_cli.geometry.align import icp
from smnet_cli.geometry.normals import pca_normals
from smnet_cli.geometry.outliers import far_strays

SIGNIFICANT = 1.0  # standard errors: a smaller deviation is taken for noise
POOL = 3.0  # node spacings: the radius over which a face's leftover offsets are pooled
MIN_HITS = 8.0  # scan points (pooled) a node needs for its leftover to count
K = 4  # nodes spanning the surface under a scan point
REACH = 3.0  # node spacings: a scan point farther than this from every node reads nothing
PRIOR = 1.0  # the apparent commands' prior spread around the applied ones (command units)


@dataclass(frozen=True)
class Observation:
    """One rescan read at the model's nodes."""

    commands: np.ndarray  # (A,) the commands the device was given
    beta: np.ndarray  # (A,) the apparent commands: the ideal model's best account of the scan
    beta_sd: np.ndarray  # (A,) their standard errors
    shape: np.ndarray  # (n, 3) the measured surface
    leftover: np.ndarray  # (n, 3) its part no response makes (zero where within the noise)
    observed: np.ndarray  # (n,) bool, nodes the scan covers
    turn_deg: float  # the registration's rotation (the scan's pose change)
    rmse: float  # the registration's residual, metres


def node_spacing(rest: np.ndarray) -> float:
    """The median distance of a node to its nearest neighbour."""
    d, _ = cKDTree(rest).query(rest, k=2)
    return float(np.median(d[:, 1]))


def register(scan: np.ndarray, predicted: np.ndarray, spacing: float):
    """The rigid motion (IcpResult) taking `scan` (m, 3) onto `predicted` (n, 3): the robust
    boxes' centres first (a missing face moves a centroid, not the box of the other faces), then
    ICP with a shrinking correspondence cut, at most 15 degrees."""
    lo, hi = np.percentile(scan, [1, 99], axis=0)
    t0 = (predicted.min(axis=0) + predicted.max(axis=0)) / 2 - (lo + hi) / 2
    size = float(np.linalg.norm(np.ptp(predicted, axis=0)))
    res = icp(scan, predicted, init=(np.eye(3), t0), max_correspondence=0.1 * size)
    return icp(scan, predicted, init=(res.R, res.t), max_correspondence=REACH * spacing)


def observe(
    commands: np.ndarray,
    scan: np.ndarray,
    rest: np.ndarray,
    basis: np.ndarray,
    normals: np.ndarray,
    spacing: float | None = None,
) -> Observation:
    """Read `scan` (m, 3) of the device at `commands` (A,) against the ideal model (`rest`
    (n, 3), `basis` (A, n, 3)), whose outward rest normals are `normals` (n, 3)."""
    c = np.asarray(commands, dtype=np.float64)
    predicted = rest + np.tensordot(c, basis, axes=1)  # (n, 3)
    spacing = node_spacing(rest) if spacing is None else spacing
    scan = np.asarray(scan, dtype=np.float64)
    scan = scan[far_strays(scan)]
    reg = register(scan, predicted, spacing)
    s = reg.apply(scan)  # (m, 3) in the model's frame
    # the deformed surface's normals, turned the way the rest face points
    nrm = pca_normals(predicted, k=9)
    nrm[np.einsum("ij,ij->i", nrm, normals) < 0] *= -1.0
    # each scan point against the surface the model's K nearest nodes span (inverse-distance
    # weights): a point read at its one nearest node blurs the responses by the scanner's
    # spacing, a bias that stays after averaging many scans (0.08-0.1 of a command, pneumatic)
    dist, j = cKDTree(predicted).query(s, k=K)  # (m, K)
    near = dist[:, 0] < REACH * spacing
    s, dist, j = s[near], dist[near], j[near]
    w = 1.0 / (dist + 0.05 * spacing) ** 2
    w /= w.sum(axis=1, keepdims=True)  # (m', K)
    foot = np.einsum("mk,mkx->mx", w, predicted[j])  # (m', 3) the surface under each point
    up = np.einsum("mk,mkx->mx", w, nrm[j])
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    along = np.einsum("ij,ij->i", s - foot, up)  # (m',) normal offsets
    # the apparent commands: ridge least squares on the points' offsets, with six columns of a
    # small rigid motion beside them: registration leaves the part of the model's error that
    # looks rigid, which the responses must not be bent to explain
    a_count = basis.shape[0]
    arm = np.cross(predicted - predicted.mean(axis=0), nrm)  # (n, 3) (w x p) . n = w . (p x n)
    node_cols = np.concatenate([np.einsum("anx,nx->na", basis, nrm), nrm, arm / spacing], axis=1)
    cols = np.einsum("mk,mka->ma", w, node_cols[j])  # (m', A + 6)
    gram = cols.T @ cols  # (A + 6, A + 6)
    rhs = cols.T @ along
    tiny = 1e-6 * max(float(np.trace(gram)) / len(gram), 1e-30) * np.eye(len(gram))
    x = np.linalg.solve(gram + tiny, rhs)
    sigma2 = float(np.sum((along - cols @ x) ** 2) / max(len(along) - len(gram), 1)) + 1e-30
    ridge = tiny.copy()
    ridge[np.diag_indices(a_count)] = sigma2 / PRIOR**2  # the rigid part goes unpenalised
    inv = np.linalg.inv(gram + ridge)
    x = inv @ rhs
    d_beta = x[:a_count]
    beta_sd = np.sqrt(np.maximum(sigma2 * np.diag(inv)[:a_count], 0.0))
    n = len(predicted)
    hits = np.bincount(j[:, 0], minlength=n).astype(np.float64)  # (n,)
    # what no response can make (a nonlinear device's own shapes), per face, pooled over the
    # face's nearby nodes and read at its edge and corner nodes too: where the faces meet sets
    # a cube's largest norm, so the judged figure's scale; kept only where it stands out of the
    # noise (on a pneumatic cube it is the noise)
    leftover = np.zeros((n, 3))
    faces, on = face_membership(rest, normals, spacing)  # (F, 3), (n, F)
    res = along - cols @ x  # (m',)
    face_of = np.argmax(np.where(on[j[:, 0]], up @ faces.T, -np.inf), axis=1)  # (m',)
    for f, axis in enumerate(faces):
        mine = face_of == f
        tilt = np.maximum(up[mine] @ axis, 0.5)  # along the face's normal, not the point's
        hits = np.bincount(j[mine, 0], minlength=n).astype(np.float64)
        sums = np.bincount(j[mine, 0], weights=res[mine] / tilt, minlength=n)
        p_hits, p_sums = _pool(predicted, on[:, f], hits, sums, POOL * spacing)
        left = shrink(p_sums / np.maximum(p_hits, 1.0), np.sqrt(sigma2 / np.maximum(p_hits, 1e-9)))
        left[(p_hits < MIN_HITS) | ~on[:, f]] = 0.0
        leftover += left[:, None] * axis
    hits = np.bincount(j[:, 0], minlength=n)
    seen = hits > 0
    shape = predicted + np.tensordot(d_beta, basis, axes=1) + leftover
    return Observation(c, c + d_beta, beta_sd, shape, leftover, seen, reg.angle_deg, reg.rmse)


def shrink(d: np.ndarray, sd: np.ndarray, z: float = SIGNIFICANT) -> np.ndarray:
    """`d` with what noise of standard error `sd` could make taken out (positive-part
    James-Stein per entry): a deviation within a few standard errors is not acted on."""
    keep = 1.0 - (z * sd) ** 2 / np.maximum(d * d, 1e-300)
    return d * np.clip(keep, 0.0, 1.0)


def face_membership(rest: np.ndarray, normals: np.ndarray, spacing: float):
    """The faces' outward normals (F, 3) and which nodes lie on each (n, F) bool: a cube's six
    faces, its edge and corner nodes on two or three; any other surface's distinct normals."""
    faces = np.unique(np.round(normals, 6), axis=0)  # (F, 3)
    if len(faces) != 6:  # not a cube: each node on the face its own normal names
        return faces, np.isclose(normals[:, None, :], faces[None]).all(axis=2)
    height = rest @ faces.T  # (n, 6) each node's height along each face's normal
    return faces, height > height.max(axis=0) - 0.5 * spacing


def _pool(points, member, hits, sums, radius):
    """Sums of `hits` and `sums` (n,) over the nodes within `radius`, among `member` nodes."""
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")  # (P, 2)
    same = member[pairs[:, 0]] & member[pairs[:, 1]]
    a, b = pairs[same, 0], pairs[same, 1]
    n = len(points)
    out_h = hits + np.bincount(a, hits[b], n) + np.bincount(b, hits[a], n)
    out_s = sums + np.bincount(a, sums[b], n) + np.bincount(b, sums[a], n)
    return out_h, out_s
