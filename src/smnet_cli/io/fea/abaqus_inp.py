"""Abaqus input files (`.inp`): rest node coordinates per instance, for `--rest model.inp`.

`*Node` blocks inside `*Part` hold part-local coordinates; each `*Instance, name=I, part=P` places
part P in the assembly with an optional translation line (tx, ty, tz) and an optional rotation line
(ax, ay, az, bx, by, bz, angle): the Abaqus convention is translation first, then a rotation by
`angle` degrees about the axis from point a to point b, right-handed. A flat input file with no
parts is one instance named `PART-1-1`, as Abaqus names it in the ODB. `*Node` in the assembly
belongs to instance `ASSEMBLY`. `*Include, input=...` is followed relative to the including file.
Instance names are upper-cased, as in the reports.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from smnet_cli.errors import ReadError
from smnet_cli.io.fea.base import LABEL_BITS, NodalData
from smnet_cli.io.fea.units import length_factor
from smnet_cli.io.text import decode_text, read_bytes


def rotation_matrix(axis: np.ndarray, angle_deg: float) -> np.ndarray:
    """Right-handed rotation by `angle_deg` about the unit vector `axis` (Rodrigues)."""
    k = axis / np.linalg.norm(axis)
    t = np.radians(angle_deg)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(t) * kx + (1 - np.cos(t)) * (kx @ kx)


def _keyword(line: str) -> tuple[str, dict[str, str]]:
    parts = [p.strip() for p in line[1:].split(",")]
    params = {}
    for p in parts[1:]:
        if "=" in p:
            k, v = p.split("=", 1)
            params[k.strip().lower()] = v.strip().strip('"')
        elif p:
            params[p.lower()] = ""
    return parts[0].lower().replace(" ", ""), params


def _floats(line: str, path, no: int, what: str) -> list[float]:
    try:
        return [float(x) for x in line.replace(",", " ").split()]
    except ValueError:
        raise ReadError(
            f"expected numbers for {what}, found {line.strip()[:50]!r}", path, no
        ) from None


def _lines(path: Path, text: str, depth: int = 0):
    """(path, line number, text) over the file and its *Include files, comments dropped."""
    for no, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("**"):
            continue
        if line.startswith("*") and _keyword(line)[0] == "include":
            inc = _keyword(line)[1].get("input")
            if not inc or depth > 8:
                raise ReadError("expected *Include, input=FILE", path, no)
            sub = (path.parent / inc) if not Path(inc).is_absolute() else Path(inc)
            yield from _lines(sub, decode_text(read_bytes(sub), sub), depth + 1)
            continue
        yield path, no, line


def read_buffer(
    data: bytes | str, path: str | os.PathLike = "<text>", length_unit: str | None = None, **_
) -> NodalData:
    """Rest positions of every instance's nodes, in metres (input files state no unit)."""
    scale = 1.0 if length_unit is None else length_factor(length_unit)
    p = Path(path)
    text = decode_text(data, path)
    parts: dict[str, dict[int, list[float]]] = {}
    instances: list[tuple[str, str, list[list[float]], int]] = []  # name, part, transform lines
    loose: dict[str, dict[int, list[float]]] = {}  # nodes outside parts: instance -> nodes
    ctx, part, inst = "top", None, None
    target: dict[int, list[float]] | None = None
    transform_next = False
    inst_lines: list[list[float]] = []
    for fp, no, line in _lines(p, text):
        if line.startswith("*"):
            kw, params = _keyword(line)
            target, transform_next = None, False
            if kw == "part":
                ctx, part = "part", params.get("name", "").upper()
                parts[part] = {}
            elif kw == "endpart":
                ctx, part = "top", None
            elif kw == "assembly":
                ctx = "assembly"
            elif kw == "endassembly":
                ctx = "top"
            elif kw == "instance":
                name, pname = params.get("name", "").upper(), params.get("part", "").upper()
                if not name:
                    raise ReadError("expected *Instance, name=..., part=...", fp, no)
                inst, inst_lines = name, []
                instances.append((name, pname, inst_lines, no))
                ctx, transform_next = "instance", True
            elif kw == "endinstance":
                ctx, inst = "assembly", None
            elif kw == "node":
                if params.get("system", "r").lower() not in ("r", ""):
                    raise ReadError(
                        f"*Node, system={params['system']}: only rectangular coordinates are read",
                        fp,
                        no,
                    )
                if ctx == "part":
                    target = parts[part]
                elif ctx == "instance":
                    target = loose.setdefault(inst, {})
                else:
                    target = loose.setdefault("ASSEMBLY" if ctx == "assembly" else "PART-1-1", {})
            continue
        if target is not None:
            vals = _floats(line, fp, no, "a node (label, x, y[, z])")
            if len(vals) not in (3, 4) or vals[0] != int(vals[0]):
                raise ReadError(f"expected label, x, y[, z], found {line[:50]!r}", fp, no)
            target[int(vals[0])] = (vals[1:] + [0.0])[:3]
        elif transform_next and len(inst_lines) < 2:  # only right after *Instance
            vals = _floats(line, fp, no, "an *Instance transform")
            if len(vals) not in (3, 7):
                raise ReadError(
                    f"expected a translation (3 values) or rotation (7 values), found {len(vals)}",
                    fp,
                    no,
                )
            inst_lines.append(vals)

    names: list[str] = []
    blocks = []
    for name, pname, tf, no in instances:
        if pname not in parts and name not in loose:
            raise ReadError(f"instance {name} uses part {pname!r}, which is not defined", p, no)
        nodes = dict(parts.get(pname, {}))
        nodes.update(loose.pop(name, {}))  # nodes defined inside *Instance: part-local too
        lab = np.array(sorted(nodes), dtype=np.int64)
        xyz = np.array([nodes[i] for i in lab], dtype=np.float64).reshape(-1, 3)
        translation = tf[0] if tf and len(tf[0]) == 3 else [0.0, 0.0, 0.0]
        xyz = xyz + np.array(translation)
        rot = next((v for v in tf if len(v) == 7), None)
        if rot is not None:
            a, b = np.array(rot[:3]), np.array(rot[3:6])
            if np.allclose(a, b):
                raise ReadError("rotation axis points a and b coincide", p, no)
            xyz = a + (xyz - a) @ rotation_matrix(b - a, rot[6]).T  # (n, 3)
        names.append(name)
        blocks.append((lab, xyz))
    for name, nodes in loose.items():
        lab = np.array(sorted(nodes), dtype=np.int64)
        names.append(name)
        blocks.append((lab, np.array([nodes[i] for i in lab], dtype=np.float64).reshape(-1, 3)))
    if not blocks or sum(b[0].size for b in blocks) == 0:
        raise ReadError(
            "expected *Node definitions, found none", path, hint="is this an .inp file?"
        )
    keys = np.concatenate([(np.int64(i) << LABEL_BITS) | lab for i, (lab, _) in enumerate(blocks)])
    xyz = np.concatenate([x for _, x in blocks]) * scale
    return NodalData(
        path=os.fspath(path),
        instances=names,
        inst_index=(keys >> LABEL_BITS).astype(np.int32),
        labels=keys & ((1 << LABEL_BITS) - 1),
        rest=xyz,
        frame="rest geometry from the input file",
        unit=f"--length-unit {length_unit}" if length_unit else "m (assumed)",
    )


def read(path: str | os.PathLike, **options) -> NodalData:
    return read_buffer(read_bytes(path), path, **options)
