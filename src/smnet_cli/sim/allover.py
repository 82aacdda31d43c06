"""Targets shaped all over, as real clay and CAD models are (`smnet targets --regime all-over`).

The paper's demos are clay cubes dented all over by hand and a CAD cube with a word raised on
each face; every face carries something, often on top of the cube pressed, tilted or bulged as a
whole, and much of it beyond what the device can reach. `AllOver` draws that kind: for each face
either a word of raised or engraved letters (strokes from half an actuator cell up) or many dents
and pushes of several sizes, and with probability `BODY` a whole-body deformation on top.

A target is a field, not a fixed displacement: `AllOver.draw(rng)` returns a `Field` that gives
the displacement at any point of the rest surface with its outward normal. The raw dataset
stores it at the rest nodes; a written scan evaluates it at the scanner's own points, so a letter
stroke narrower than the FEA node spacing still has its edges in the scan.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

BODY = 0.8  # probability of a whole-body deformation under the faces' features
FEATURE_AMP = (0.4, 2.0)  # letters and dents, times the device's reach
BODY_AMP = (0.5, 3.0)  # whole-body deformations, times the device's reach
STROKE_CELLS = (0.5, 1.5)  # stroke width, in actuator cells
DENT_CELLS = (0.5, 2.5)  # dent and push radius (Gaussian sigma), in actuator cells
DENTS = (6, 20)  # dents and pushes on a dented face
DENT_DEPTH = 0.25  # a dent at most this times its radius deep: a thumb's, not a needle's
BODIES = ("press", "tilt", "bulge", "twist", "bend", "taper")

# A stroke font on the unit square, a polyline per stroke: every letter here is a few strokes
# about as wide as the pen, as a CAD word or a clay one is
FONT: dict[str, list[list[tuple[float, float]]]] = {
    "A": [[(0, 0), (0.5, 1), (1, 0)], [(0.25, 0.45), (0.75, 0.45)]],
    "C": [[(1, 0.85), (0.6, 1), (0.1, 0.75), (0.1, 0.25), (0.6, 0), (1, 0.15)]],
    "D": [[(0, 0), (0, 1), (0.6, 0.95), (1, 0.5), (0.6, 0.05), (0, 0)]],
    "E": [[(1, 1), (0, 1), (0, 0), (1, 0)], [(0, 0.5), (0.7, 0.5)]],
    "F": [[(1, 1), (0, 1), (0, 0)], [(0, 0.5), (0.7, 0.5)]],
    "H": [[(0, 0), (0, 1)], [(1, 0), (1, 1)], [(0, 0.5), (1, 0.5)]],
    "I": [[(0.5, 0), (0.5, 1)], [(0.2, 1), (0.8, 1)], [(0.2, 0), (0.8, 0)]],
    "K": [[(0, 0), (0, 1)], [(1, 1), (0, 0.45), (1, 0)]],
    "L": [[(0, 1), (0, 0), (0.8, 0)]],
    "M": [[(0, 0), (0, 1), (0.5, 0.4), (1, 1), (1, 0)]],
    "N": [[(0, 0), (0, 1), (1, 0), (1, 1)]],
    "O": [[(0.5, 0), (0.05, 0.3), (0.05, 0.7), (0.5, 1), (0.95, 0.7), (0.95, 0.3), (0.5, 0)]],
    "P": [[(0, 0), (0, 1), (0.8, 0.95), (0.9, 0.7), (0.7, 0.5), (0, 0.5)]],
    "R": [[(0, 0), (0, 1), (0.8, 0.95), (0.9, 0.7), (0.7, 0.5), (0, 0.5)], [(0.4, 0.5), (1, 0)]],
    "S": [[(1, 0.9), (0.5, 1), (0.05, 0.75), (0.95, 0.25), (0.5, 0), (0, 0.1)]],
    "T": [[(0, 1), (1, 1)], [(0.5, 1), (0.5, 0)]],
    "U": [[(0, 1), (0, 0.25), (0.5, 0), (1, 0.25), (1, 1)]],
    "V": [[(0, 1), (0.5, 0), (1, 1)]],
    "W": [[(0, 1), (0.25, 0), (0.5, 0.6), (0.75, 0), (1, 1)]],
    "X": [[(0, 0), (1, 1)], [(0, 1), (1, 0)]],
    "Y": [[(0, 1), (0.5, 0.5), (1, 1)], [(0.5, 0.5), (0.5, 0)]],
    "Z": [[(0, 1), (1, 1), (0, 0), (1, 0)]],
}


def _segments_distance(q: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """Distance of 2-D points q (n, 2) to the nearest of the segments segs (s, 2, 2): (n,)."""
    a, ab = segs[:, 0], segs[:, 1] - segs[:, 0]  # (s, 2)
    rel = q[:, None, :] - a[None]  # (n, s, 2)
    t = np.clip((rel * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-30), 0, 1)  # (n, s)
    return np.linalg.norm(rel - t[..., None] * ab, axis=-1).min(axis=1)


def _plateau(d: np.ndarray, half: float) -> np.ndarray:
    """A rounded stroke profile: 1 on the stroke's core, a cosine shoulder a fifth of the width
    either side of its edge, 0 beyond (raised CAD letters with filleted edges)."""
    e = 0.4 * half
    t = np.clip((d - (half - e)) / (2 * e), 0, 1)
    return 0.5 * (1 + np.cos(np.pi * t))


@dataclass
class Face:
    """One face of the rest surface: its outward normal, centre and in-plane axes (u, v)."""

    normal: np.ndarray
    centre: np.ndarray
    u: np.ndarray
    v: np.ndarray
    half: float  # half its extent along u and v


@dataclass
class Field:
    """A drawn target: per-face features and a whole-body deformation; call it on points."""

    faces: list[tuple[Face, str, np.ndarray, float]]  # (face, kind, params, amplitude m)
    body: tuple[str, np.ndarray, float] | None  # (kind, axis, amplitude m)
    centre: np.ndarray
    size: float
    recipe: list[dict] = field(default_factory=list)

    def __call__(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Displacement (n, 3) at rest-surface points (n, 3) with outward normals (n, 3)."""
        p = np.asarray(points, dtype=np.float64)
        out = np.zeros_like(p)
        for face, kind, params, amp in self.faces:
            on = normals @ face.normal > 0.9  # (n,) this face's points
            if not on.any():
                continue
            rel = p[on] - face.centre
            q = np.stack([rel @ face.u, rel @ face.v], axis=1)  # (m, 2) face coordinates
            if kind == "word":
                segs, half = params[:-1].reshape(-1, 2, 2), float(params[-1])
                w = _plateau(_segments_distance(q, segs), half)
            else:  # dents: rows of (u, v, radius, signed weight)
                d2 = ((q[:, None, :] - params[None, :, :2]) ** 2).sum(-1)  # (m, k)
                w = (np.exp(-d2 / (2 * params[None, :, 2] ** 2)) * params[None, :, 3]).sum(1)
            out[on] += amp * w[:, None] * face.normal
        if self.body is not None:
            out += self._body(p)
        return out

    def _body(self, p: np.ndarray) -> np.ndarray:
        kind, k, amp = self.body
        x = p - self.centre  # (n, 3)
        s = x @ k / self.size  # (n,) coordinate along the axis, about [-0.3, 0.3]
        lateral = x - np.outer(x @ k, k)
        if kind == "press":  # shorter along k, wider across: clay pressed on a table
            d = -np.outer(s, k) + 0.5 * lateral / self.size
        elif kind == "tilt":  # a shear: the top slides sideways
            j = np.cross(k, [1.0, 0.0, 0.0] if abs(k[0]) < 0.9 else [0.0, 1.0, 0.0])
            d = np.outer(s, j / np.linalg.norm(j))
        elif kind == "bulge":  # the middle of the sides pushed out
            d = (1 - (s / 0.3) ** 2)[:, None] * lateral / self.size
        elif kind == "twist":
            d = np.cross(k, x) * s[:, None] / self.size
        elif kind == "bend":
            j = np.cross(k, [0.0, 0.0, 1.0] if abs(k[2]) < 0.9 else [1.0, 0.0, 0.0])
            d = np.outer(s**2, j / np.linalg.norm(j))
        else:  # taper
            d = s[:, None] * lateral / self.size
        peak = float(np.linalg.norm(d, axis=1).max()) or 1.0
        return d * (amp / peak)


def cube_faces(rest: np.ndarray, normals: np.ndarray) -> list[Face]:
    """The faces of a rest surface: one per distinct outward normal carried by many nodes
    (six for a cube, one for a plate's top)."""
    keys, counts = np.unique(np.round(normals, 3), axis=0, return_counts=True)
    faces = []
    for nrm in keys[counts >= 0.05 * len(rest)]:
        on = normals @ nrm > 0.9
        a = np.cross(nrm, [1.0, 0.0, 0.0] if abs(nrm[0]) < 0.9 else [0.0, 1.0, 0.0])
        u = a / np.linalg.norm(a)
        v = np.cross(nrm, u)
        c = rest[on].mean(axis=0)
        rel = rest[on] - c
        half = float(max(np.abs(rel @ u).max(), np.abs(rel @ v).max()))
        faces.append(Face(nrm / np.linalg.norm(nrm), c, u, v, half))
    return faces


class AllOver:
    """Draws targets shaped all over on a device's rest surface (n, 3) with outward normals."""

    def __init__(self, rest: np.ndarray, normals: np.ndarray, reach: float, cell: float):
        self.rest, self.normals, self.reach, self.cell = rest, normals, reach, cell
        self.centre = rest.mean(axis=0)
        self.size = float(np.linalg.norm(np.ptp(rest, axis=0)))
        self.faces = cube_faces(rest, normals)

    def _word(self, face: Face, rng) -> np.ndarray:
        """A word of 1-4 letters across the face: segments (s, 2, 2) and the half stroke."""
        k = int(rng.integers(1, 5))
        letters = [sorted(FONT)[i] for i in rng.integers(len(FONT), size=k)]
        span = 2 * face.half * rng.uniform(0.7, 0.9)  # the word's width on the face
        height = min(span / k * 1.3, 2 * face.half * 0.8)
        width = min(span / k, height)
        half = min(self.cell * rng.uniform(*STROKE_CELLS), 0.15 * width) / 2
        segs = []
        for i, ch in enumerate(letters):
            for line in FONT[ch]:
                p = np.asarray(line, dtype=float)
                x = -span / 2 + (i + 0.1 + 0.8 * p[:, 0]) * span / k
                y = (p[:, 1] - 0.5) * height
                segs += [np.stack([x, y], 1)[j : j + 2] for j in range(len(p) - 1)]
        segs = np.asarray(segs)  # (s, 2, 2)
        t = rng.uniform(-0.15, 0.15)  # a slightly rotated word
        rot = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
        segs = segs @ rot.T + rng.uniform(-0.1, 0.1, size=2) * face.half
        return np.concatenate([segs.ravel(), [half]])

    def _dents(self, face: Face, rng) -> np.ndarray:
        """Many dents and pushes of several sizes: rows (u, v, radius, signed weight)."""
        k = int(rng.integers(DENTS[0], DENTS[1] + 1))
        uv = rng.uniform(-1, 1, size=(k, 2)) * face.half
        r = self.cell * np.exp(rng.uniform(*np.log(DENT_CELLS), size=k))
        sign = np.where(rng.random(k) < 0.7, -1.0, 1.0)  # mostly dents, as fingers leave them
        return np.column_stack([uv, r, sign * rng.uniform(0.3, 1.0, size=k)])

    def draw(self, rng: np.random.Generator) -> Field:
        """One target: every face worded or dented, and maybe a whole-body deformation."""
        faces, recipe = [], []
        words = rng.random() < 0.5  # a model is lettered or hand-moulded, as the paper's demos
        for face in self.faces:
            kind = "word" if (rng.random() < 0.85) == words else "dents"
            params = self._word(face, rng) if kind == "word" else self._dents(face, rng)
            amp = self.reach * rng.uniform(*FEATURE_AMP)
            amp *= 1 if (kind == "dents" or rng.random() < 0.7) else -1  # raised or engraved
            if kind == "dents":  # clay: a dent is at most about as deep as it is wide
                params[:, 3] = np.sign(params[:, 3]) * np.minimum(
                    np.abs(params[:, 3]), DENT_DEPTH * params[:, 2] / abs(amp)
                )
            faces.append((face, kind, params, amp))
            recipe.append({"kind": kind, "amplitude_m": round(float(amp), 9)})
        body = None
        if rng.random() < BODY:
            kind = BODIES[rng.integers(len(BODIES))]
            axis = np.eye(3)[rng.integers(3)]
            amp = self.reach * rng.uniform(*BODY_AMP) * (1 if rng.random() < 0.5 else -1)
            body = (kind, axis, amp)
            recipe.append({"kind": kind, "amplitude_m": round(float(amp), 9)})
        return Field(faces, body, self.centre, self.size, recipe)

    def sculpt(self, rng: np.random.Generator) -> tuple[np.ndarray, list[dict], Field]:
        """One target's displacement at the rest nodes (n, 3), its recipe, and its field."""
        f = self.draw(rng)
        return f(self.rest, self.normals), f.recipe, f


def cell_size(rest: np.ndarray, kind: str | None, n_actuators: int) -> float:
    """About one actuator cell's edge: the surface area over the actuator count, square-rooted
    (a cube's six faces, a plate's top)."""
    ext = np.ptp(rest, axis=0)
    if kind == "cube":
        area = 2 * (ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2])
    else:
        e = np.sort(ext)[::-1]
        area = e[0] * e[1]
    return float(np.sqrt(area / max(n_actuators, 1)))
