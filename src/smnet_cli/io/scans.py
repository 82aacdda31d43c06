"""Scan readers and a PLY writer: every format gives an (M, 3) float64 point array.

Formats (by extension, or forced with `fmt`; `-` reads stdin and needs `fmt`):

- ply: ascii / binary little or big endian, float or double, our own parser for point clouds
  (what scanners and Open3D write); a PLY with faces is a mesh, sampled like the others.
- obj, stl, off, glb/gltf: meshes (trimesh), sampled evenly (area-weighted) on their surface
  with a seed; a mesh file without faces gives its vertices.
- xyz, txt, csv, pts: one point per line, the first three numbers (spaces or commas); `#` lines
  and one header line are skipped.
- npy: an (M, >=3) array (`allow_pickle=False`), the first three columns.
- pcd: through open3d, when installed (`pip install 'smnet-cli[open3d]'`).

Every cloud is checked (`validate_cloud`): finite, within +-MAX_COORD, three coordinates, enough
points, not all equal; the text readers (xyz, ASCII PLY) name the line of a bad value. A file whose
content is another format than the one asked for (a PLY read with --format stl) is named as such.
"""

from __future__ import annotations

import io
import os
import sys
from pathlib import Path
from typing import BinaryIO

import numpy as np

from smnet_cli import __version__
from smnet_cli.atomic import atomic_open
from smnet_cli.errors import InputError, MissingDependencyError, ReadError, UsageError

EXTENSIONS = {
    ".ply": "ply",
    ".obj": "obj",
    ".stl": "stl",
    ".off": "off",
    ".glb": "glb",
    ".gltf": "gltf",
    ".xyz": "xyz",
    ".txt": "xyz",
    ".csv": "xyz",
    ".pts": "xyz",
    ".npy": "npy",
    ".pcd": "pcd",
}
FORMATS = sorted(set(EXTENSIONS.values()))
# no scan in any length unit (m, mm, um) has a coordinate beyond 1e9; larger values are corrupt
# data, and they overflow the extents and distances (inf, numpy RuntimeWarnings) further on
MAX_COORD = 1e9
_MAGIC = {b"ply": "ply", b"glTF": "glb", b"\x93NUMPY": "npy", b"OFF": "off"}
MESH_FORMATS = ("obj", "stl", "off", "glb", "gltf")
_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}


def detect_format(path: str | os.PathLike, fmt: str | None = None) -> str:
    """The reader for `path`: `fmt` when given, else from the extension."""
    if fmt:
        f = fmt.lower().lstrip(".")
        f = EXTENSIONS.get("." + f, f)
        if f not in FORMATS:
            raise UsageError(f"--format {fmt!r}: choose one of {', '.join(FORMATS)}")
        return f
    if str(path) == "-":
        raise UsageError(
            "reading a scan from stdin (-) needs --format",
            hint=f"e.g. --format ply (one of {', '.join(FORMATS)})",
        )
    ext = Path(path).suffix.lower()
    if ext not in EXTENSIONS:
        raise InputError(
            f"unknown scan format {ext or '(no extension)'!r}",
            path,
            hint=f"use one of {', '.join(sorted(EXTENSIONS))}, or pass --format",
        )
    return EXTENSIONS[ext]


def read_scan(
    path: str | os.PathLike,
    fmt: str | None = None,
    *,
    mesh_points: int = 20000,
    seed: int = 0,
    min_points: int = 4,
) -> np.ndarray:
    """Read a scan file (or `-` for stdin) as (M, 3) float64 points, validated."""
    kind = detect_format(path, fmt)
    if str(path) == "-":
        data, name = sys.stdin.buffer.read(), "<stdin>"
    else:
        p = Path(path)
        check_scan_path(p)
        data, name = p.read_bytes(), str(p)
    pts = read_buffer(io.BytesIO(data), kind, name, mesh_points=mesh_points, seed=seed)
    return validate_cloud(pts, name, min_points)


def check_scan_path(p: Path) -> None:
    """A scan must be a regular file: a FIFO or a device would be read once, or block forever."""
    if p.is_file():
        return
    if p.is_dir():
        raise InputError("is a folder, not a scan file", p, hint="give the scan files in it")
    if p.exists():
        raise InputError(
            "not a regular file (a pipe, socket or device), so it cannot be read as a scan",
            p,
            hint="save the scan to a file first, or pipe it in as - with --format",
        )
    raise InputError("no such scan file", p, hint="check the path")


def read_buffer(
    f: BinaryIO, kind: str, name: str = "<buffer>", *, mesh_points: int = 20000, seed: int = 0
) -> np.ndarray:
    """Parse an open binary stream of format `kind` (see FORMATS)."""
    head = f.read(8)
    f.seek(0)
    actual = next((k for m, k in _MAGIC.items() if head.startswith(m)), None)
    # a PLY forced as --format stl would reach a text decoder that fails obscurely; say what it is
    if actual is not None and actual != kind and not (actual == "glb" and kind == "gltf"):
        raise ReadError(
            f"the file is a {actual.upper()}, not {kind.upper()}",
            name,
            hint=f"pass --format {actual}, or leave --format out to go by the extension",
        )
    if kind == "ply":
        return _read_ply(f, name, mesh_points, seed)
    if kind in MESH_FORMATS:
        return _read_mesh(f, kind, name, mesh_points, seed)
    if kind == "xyz":
        return _read_xyz(f, name)
    if kind == "npy":
        return _read_npy(f, name)
    if kind == "pcd":
        return _read_pcd(f, name)
    raise UsageError(f"unknown scan format {kind!r}")


def validate_cloud(points: np.ndarray, name: str = "<points>", min_points: int = 4) -> np.ndarray:
    """(M, 3) float64, finite, at least `min_points`, not all equal; else a one-line InputError."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(
            f"expected points with 3 coordinates, got an array of shape {p.shape}",
            name,
            hint="a 2D file (x, y only) is not a 3D scan",
        )
    bad = first_bad_point(p)
    if bad is not None:
        raise InputError(
            f"point {bad} (counting from 0) {bad_point_text(p[bad])}",
            name,
            hint=_CLEAN,
        )
    if len(p) < min_points:
        raise InputError(f"{len(p)} points; at least {min_points} are needed", name)
    if float(np.ptp(p, axis=0).max()) == 0.0:
        raise InputError("all points are equal", name, hint="is this the right file?")
    return p


_CLEAN = "clean the scan (remove invalid points) first"


def first_bad_point(p: np.ndarray) -> int | None:
    """Index of the first row (of (M, 3)) with a NaN, inf or |value| > MAX_COORD, else None."""
    ok = (np.abs(p) <= MAX_COORD).all(axis=1)  # NaN compares False: caught as well
    return None if ok.all() else int(np.flatnonzero(~ok)[0])


def bad_point_text(row: np.ndarray) -> str:
    if not np.isfinite(row).all():
        return "has a NaN or infinite coordinate"
    big = float(row[np.argmax(np.abs(row))])
    return f"has the coordinate {big:g}, beyond +-{MAX_COORD:g} (no scan in any unit is that large)"


# -- PLY ----------------------------------------------------------------------------------------


def _read_ply(f: BinaryIO, name: str, mesh_points: int, seed: int) -> np.ndarray:
    raw = f.read()
    end = raw.find(b"end_header")
    if not raw.startswith(b"ply") or end < 0:
        raise ReadError("not a PLY file (no 'ply' magic or no end_header)", name)
    header = raw[:end].decode("ascii", "replace").splitlines()
    body_start = raw.index(b"\n", end) + 1
    fmt, elements = None, []  # elements: [name, count, [(prop, type) | (prop, "list", ct, it)]]
    for lineno, line in enumerate(header, 1):
        tok = line.split()
        if not tok or tok[0] in ("ply", "comment", "obj_info"):
            continue
        try:
            if tok[0] == "format":
                fmt = tok[1]
            elif tok[0] == "element":
                elements.append([tok[1], int(tok[2]), []])
            elif tok[0] == "property":
                if tok[1] == "list":
                    elements[-1][2].append((tok[4], "list", tok[2], tok[3]))
                else:
                    elements[-1][2].append((tok[2], _PLY_TYPES[tok[1]]))
        except (IndexError, KeyError, ValueError):
            raise ReadError(f"bad header line {line.strip()!r}", name, lineno) from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise ReadError(f"unsupported PLY format {fmt!r}", name)
    has_faces = any(p[1] == "list" for e in elements for p in e[2] if e[1] > 0)
    if has_faces:  # a mesh: let trimesh parse it, then sample the surface
        return _read_mesh(io.BytesIO(raw), "ply", name, mesh_points, seed)
    if not elements or elements[0][0] != "vertex":
        raise ReadError("the first PLY element is not 'vertex'", name)
    _, count, props = elements[0]
    names = [p[0] for p in props]
    if not {"x", "y", "z"} <= set(names):
        raise ReadError(f"vertex has no x, y, z properties (found {', '.join(names)})", name)
    if count == 0:
        raise ReadError(
            "the PLY header declares 0 vertices: the file holds no points",
            name,
            hint="export the scan again (with its points)",
        )
    if fmt == "ascii":
        text = raw[body_start:].decode("ascii", "replace").split("\n")
        rows = [ln.split() for ln in text[:count]]
        try:
            arr = np.array(rows, dtype=np.float64)
        except ValueError:
            raise ReadError(f"vertex rows need {len(names)} numbers each", name) from None
        if arr.shape != (count, len(names)):
            raise ReadError(f"expected {count} vertex rows of {len(names)} values", name)
        xyz = arr[:, [names.index(a) for a in "xyz"]]
        bad = first_bad_point(xyz)
        if bad is not None:  # the line in the file: the header's lines, then one per vertex
            line = raw[:body_start].count(b"\n") + bad + 1
            raise ReadError(f"vertex {bad} {bad_point_text(xyz[bad])}", name, line, hint=_CLEAN)
        return xyz
    order = "<" if fmt == "binary_little_endian" else ">"
    dt = np.dtype([(p[0], order + p[1]) for p in props])
    need = count * dt.itemsize
    if len(raw) - body_start < need:
        raise ReadError(f"file ends early: {count} vertices need {need} bytes", name)
    v = np.frombuffer(raw, dtype=dt, count=count, offset=body_start)
    return np.stack([v[a].astype(np.float64) for a in "xyz"], axis=1)


def write_ply(
    path: str | os.PathLike,
    points: np.ndarray,
    colors: np.ndarray | None = None,
    force: bool = False,
    comment: str | None = None,
    double: bool = True,
    frame: str = "metres",
) -> Path:
    """Write points (M, 3) as a binary little-endian PLY, atomically (never clobbering without
    `force`): x, y, z as double (float with `double=False`, what `smnet reproduce` writes), then
    uchar red, green, blue when `colors` (floats in [0, 1], or uint8) are given; no faces.

    The header records the frame (`comment smnet frame=metres`): every PLY smnet writes is in
    metres, the device's or the scan's own coordinates, never the model's normalised frame, so
    that two of them can be compared (`smnet compare`) without a silent factor of ~20."""
    kind, code = ("double", "<f8") if double else ("float", "<f4")
    p = np.asarray(points, dtype=code).reshape(-1, 3)  # (M, 3)
    fields = [(a, code) for a in "xyz"]
    if colors is not None:
        c = np.asarray(colors)
        c = (np.clip(c, 0, 1) * 255).round() if c.dtype.kind == "f" else c
        c = c.astype(np.uint8).reshape(-1, 3)  # (M, 3)
        fields += [(a, "u1") for a in ("red", "green", "blue")]
    rec = np.empty(len(p), dtype=fields)
    for j, a in enumerate("xyz"):
        rec[a] = p[:, j]
    props = [f"property {kind} {a}" for a in "xyz"]
    if colors is not None:
        for j, a in enumerate(("red", "green", "blue")):
            rec[a] = c[:, j]
        props += [f"property uchar {a}" for a in ("red", "green", "blue")]
    lines = ["ply", "format binary_little_endian 1.0", f"comment written by smnet {__version__}"]
    lines.append(f"comment smnet frame={frame}")
    lines += [f"comment {line}" for line in (comment or "").splitlines()]
    header = "\n".join([*lines, f"element vertex {len(p)}", *props, "end_header"]) + "\n"
    with atomic_open(path, "wb", force=force) as fh:
        fh.write(header.encode("ascii"))
        fh.write(rec.tobytes())
    return Path(path)


# -- meshes, text, numpy, PCD ---------------------------------------------------------------------


def _read_mesh(f: BinaryIO, kind: str, name: str, mesh_points: int, seed: int) -> np.ndarray:
    import trimesh

    try:
        loaded = trimesh.load(f, file_type=kind, process=False, force=None)
    except ImportError:  # trimesh guesses a text encoding with an optional package
        raise ReadError(
            f"cannot read {kind.upper()}: the file is neither binary {kind.upper()} nor UTF-8 text",
            name,
            hint="check that the file is a complete scan of this format",
        ) from None
    except Exception as exc:  # trimesh raises many types for bad input
        raise ReadError(f"cannot read {kind.upper()}: {exc}", name) from None
    if isinstance(loaded, trimesh.Scene):
        geoms = list(loaded.dump()) if loaded.geometry else []
        if not geoms:
            raise ReadError("the scene holds no geometry", name)
        loaded = trimesh.util.concatenate(geoms)
    faces = getattr(loaded, "faces", None)
    if faces is not None and len(faces):
        _check_faces(np.asarray(faces), len(loaded.vertices), name)
    if faces is not None and len(faces) and float(loaded.area) > 0:
        pts, _ = trimesh.sample.sample_surface(loaded, int(mesh_points), seed=int(seed))
        return np.asarray(pts, dtype=np.float64)
    verts = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64)
    return verts.reshape(-1, 3) if verts.size else verts.reshape(0, 3)


def _check_faces(faces: np.ndarray, n_vertices: int, name: str) -> None:
    """A face (F, k) naming a vertex the file lacks (a truncated or corrupt mesh) would fail deep
    in the sampler: name the face instead."""
    bad = (faces < 0) | (faces >= n_vertices)  # (F, k)
    if not bad.any():
        return
    k = int(np.flatnonzero(bad.any(axis=1))[0])
    v = int(faces[k][bad[k]][0])
    raise ReadError(
        f"face {k} (counting from 0) uses vertex {v}, but the file has {n_vertices} vertices "
        f"(0..{n_vertices - 1})",
        name,
        hint="the mesh is corrupt or truncated: export it again",
    )


def _read_xyz(f: BinaryIO, name: str) -> np.ndarray:
    rows: list[list[float]] = []
    linenos: list[int] = []
    header_seen = False
    for lineno, raw in enumerate(f.read().decode("utf-8", "replace").splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith(("#", "//")):
            continue
        tok = line.replace(",", " ").replace(";", " ").split()
        try:
            vals = [float(t) for t in tok[:3]]
        except ValueError:
            if not rows and not header_seen:  # one header line (x y z ...) is allowed
                header_seen = True
                continue
            raise ReadError(f"expected numbers, found {line[:40]!r}", name, lineno) from None
        if len(vals) < 3:
            raise ReadError(
                f"expected 3 coordinates, found {len(vals)}",
                name,
                lineno,
                hint="a 2D file (x, y only) is not a 3D scan",
            )
        rows.append(vals)
        linenos.append(lineno)
    arr = np.array(rows, dtype=np.float64).reshape(-1, 3)
    bad = first_bad_point(arr)
    if bad is not None:
        raise ReadError(f"point {bad} {bad_point_text(arr[bad])}", name, linenos[bad], hint=_CLEAN)
    return arr


def _read_npy(f: BinaryIO, name: str) -> np.ndarray:
    try:
        arr = np.load(f, allow_pickle=False)
    except ValueError as exc:
        raise ReadError(f"not a plain .npy array ({exc})", name) from None
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise InputError(
            f"expected an (M, 3) array, got shape {arr.shape}",
            name,
            hint="a 2D file (x, y only) is not a 3D scan",
        )
    return np.asarray(arr[:, :3], dtype=np.float64)


def _read_pcd(f: BinaryIO, name: str) -> np.ndarray:
    try:
        import open3d as o3d
    except ImportError:
        err = MissingDependencyError("open3d", "open3d", "reading PCD files")
        err.hint = (
            "pip install 'smnet-cli[open3d]' (open3d also needs the system library "
            "libusb-1.0-0), or convert the scan to PLY"
        )
        raise err from None
    import tempfile

    with tempfile.NamedTemporaryFile(suffix=".pcd") as tmp:
        tmp.write(f.read())
        tmp.flush()
        pc = o3d.io.read_point_cloud(tmp.name)
    return np.asarray(pc.points, dtype=np.float64)
