"""Abaqus input decks for a design of experiments: one mesh file, one deck per trial, and the
commands read back from a deck.

A trial deck (`trial_00001.inp`) states its commands in an Abaqus `*Parameter` block, one
parameter per actuator, named after the actuator, in actuator order; `smnet ingest` reads the
commands back from there (`read_deck_commands`), so a lab's own deck generator only has to write
that block to be ingested the same way. The loads themselves are written as plain numbers (what
each actuator's set gets is device physics: `sim.decks`), then `*Include, input=mesh.inp` brings
in the nodes, elements and sets, which all trials share. A header comment records the device,
the seed and the trial:

    ** smnet: device=thermal seed=0 trial=trial_00001 index=1 of=1000
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from smnet_cli.errors import ReadError
from smnet_cli.io.text import decode_text, read_bytes

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_PER_LINE = 16  # Abaqus data lines hold at most 16 entries


def parameter_name(actuator: str) -> str:
    """An Abaqus parameter/set name for an actuator (letters, digits, _; a letter first).

    A sign becomes P or M (ionic3d's "+x_r0c0" and "-x_r0c0" must stay two names)."""
    name = re.sub(r"[^A-Za-z0-9_]", "_", actuator.replace("+", "P").replace("-", "M"))
    return name if _NAME.match(name) else f"A_{name}"


@dataclass
class Mesh:
    """What `mesh.inp` holds: nodes, hexahedra (C3D8 or C3D20*, Abaqus node order), named sets
    and element-face surfaces."""

    nodes: np.ndarray  # (N, 3) float64, metres; node label = row + 1
    elements: np.ndarray  # (E, 8 or 20) int64 node labels; element label = row + 1
    elsets: dict[str, np.ndarray] = field(default_factory=dict)  # name -> element labels
    nsets: dict[str, np.ndarray] = field(default_factory=dict)  # name -> node labels
    element_type: str = "C3D8"
    # name -> (n, 2) element label, face number (Abaqus S1..S6); `*Surface, type=ELEMENT`
    surfaces: dict[str, np.ndarray] = field(default_factory=dict)


def _label_lines(labels: np.ndarray) -> list[str]:
    labels = np.asarray(labels, dtype=np.int64)
    return [
        ", ".join(str(x) for x in labels[i : i + _PER_LINE])
        for i in range(0, labels.size, _PER_LINE)
    ]


def mesh_text(mesh: Mesh, title: str) -> str:
    """`mesh.inp`: *Node, *Element, *Nset, *Elset and *Surface blocks (no materials: decks
    define them). Built from whole columns: a full device's C3D20 mesh has ~10^5 nodes."""
    out = [f"** {title}", "** nodes in metres; included by every trial deck", "*Node"]
    out += map("{}, {!r}, {!r}, {!r}".format, range(1, len(mesh.nodes) + 1), *mesh.nodes.T.tolist())
    out.append(f"*Element, type={mesh.element_type}, elset=ALL_ELEMENTS")
    rows = np.column_stack([np.arange(1, len(mesh.elements) + 1), mesh.elements]).tolist()
    # a data line holds 16 entries: a C3D20's label and first 15 nodes, then ",\n" the other 5
    out += [
        ",\n".join(", ".join(map(str, r[i : i + _PER_LINE])) for i in range(0, len(r), _PER_LINE))
        for r in rows
    ]
    out += ["*Nset, nset=ALL_NODES, generate", f"1, {len(mesh.nodes)}, 1"]
    for name, labels in mesh.nsets.items():
        out += [f"*Nset, nset={name}", *_label_lines(labels)]
    for name, labels in mesh.elsets.items():
        out += [f"*Elset, elset={name}", *_label_lines(labels)]
    for name, faces in mesh.surfaces.items():
        out += [f"*Surface, type=ELEMENT, name={name}"]
        out += map("{}, S{}".format, *np.asarray(faces).T.tolist())
    return "\n".join(out) + "\n"


def parameter_block(names: list[str], values: np.ndarray) -> list[str]:
    """The `*Parameter` block carrying one trial's commands (full float64 precision)."""
    return ["*Parameter"] + [
        f"{parameter_name(n)} = {float(v)!r}" for n, v in zip(names, values, strict=True)
    ]


@dataclass
class DeckCommands:
    path: str
    names: list[str]  # parameter names, in the deck's order
    values: np.ndarray  # (n,) float64
    line: int  # the *Parameter line
    meta: dict[str, str]  # the `** smnet:` header, if any


def read_deck_commands(path: str | os.PathLike) -> DeckCommands:
    """The commands of one trial deck: its `*Parameter` block (name = number per line)."""
    p = Path(path)
    text = decode_text(read_bytes(p), p)
    names: list[str] = []
    values: list[float] = []
    meta: dict[str, str] = {}
    start, inside = 0, False
    for no, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if line.lower().startswith("** smnet:"):
            meta.update(kv.split("=", 1) for kv in line[9:].split() if "=" in kv)
            continue
        if not line or line.startswith("**"):
            continue
        if line.startswith("*"):
            if inside:
                break  # one block is the commands; later ones (expressions) are not ours
            inside = line.split(",")[0].strip().lower() == "*parameter"
            start = no if inside else start
            continue
        if inside:
            name, eq, value = line.partition("=")
            try:
                values.append(float(value))
            except ValueError:
                raise ReadError(
                    f"expected NAME = number in the *Parameter block, found {line[:60]!r}",
                    p,
                    no,
                    hint="the commands must be plain numbers, one actuator per line",
                ) from None
            if not eq or not _NAME.match(name.strip()):
                raise ReadError(f"expected NAME = number, found {line[:60]!r}", p, no)
            names.append(name.strip())
    if not names:
        raise ReadError(
            "no *Parameter block with the trial's commands",
            p,
            hint="write the commands as '*Parameter' lines 'ACTUATOR = value' (see docs/abaqus-doe.md),"
            " or pass --controls TABLE",
        )
    return DeckCommands(str(p), names, np.array(values), start, meta)


def read_mesh(path: str | os.PathLike) -> Mesh:
    """Nodes, elements, sets and surfaces of a mesh file like `mesh_text`'s (one element type;
    an element's data line that ends with a comma goes on on the next line)."""
    p = Path(path)
    text = decode_text(read_bytes(p), p)
    nodes: dict[int, list[float]] = {}
    elements: dict[int, list[int]] = {}
    sets: dict[str, dict[str, list[int]]] = {"nset": {}, "elset": {}}
    surfaces: dict[str, list[tuple[int, int]]] = {}
    kind, target, generate, etype, more = "", None, False, "C3D8", None
    for no, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("**"):
            continue
        if line.startswith("*"):
            parts = [s.strip() for s in line[1:].split(",")]
            kw = parts[0].lower()
            opts = {
                k.strip().lower(): v.strip() for k, _, v in (s.partition("=") for s in parts[1:])
            }
            kind, generate, more = kw, "generate" in opts, None
            if kw in ("nset", "elset"):
                target = sets[kw].setdefault(opts[kw].upper(), [])
            elif kw == "surface":
                target = surfaces.setdefault(opts.get("name", "").upper(), [])
            etype = opts.get("type", etype).upper() if kw == "element" else etype
            continue
        if kind == "surface" and target is not None:
            label, _, face = line.partition(",")
            try:
                target.append((int(label), int(face.strip().upper().removeprefix("S"))))
            except ValueError:
                raise ReadError(f"expected ELEMENT, Sn, found {line[:50]!r}", p, no) from None
            continue
        try:
            vals = [float(x) for x in line.rstrip(",").split(",")]
        except ValueError:
            raise ReadError(f"expected numbers, found {line[:50]!r}", p, no) from None
        if kind == "node":
            nodes[int(vals[0])] = vals[1:4]
        elif kind == "element" and more is not None:
            more.extend(int(v) for v in vals)  # the element's continuation line
        elif kind == "element":
            more = elements[int(vals[0])] = [int(v) for v in vals[1:]]
        elif kind in ("nset", "elset") and target is not None:
            if generate:
                a, b, step = (int(v) for v in vals[:3])
                target.extend(range(a, b + 1, step))
            else:
                target.extend(int(v) for v in vals)
        more = more if kind == "element" and line.endswith(",") else None
    n_lab = np.array(sorted(nodes))
    e_lab = np.array(sorted(elements))
    if n_lab.size == 0 or not np.array_equal(n_lab, np.arange(1, n_lab.size + 1)):
        raise ReadError("expected nodes labelled 1..N", p)
    return Mesh(
        nodes=np.array([nodes[i] for i in n_lab]),
        elements=np.array([elements[i] for i in e_lab], dtype=np.int64),
        elsets={k: np.array(v) for k, v in sets["elset"].items() if k != "ALL_ELEMENTS"},
        nsets={k: np.array(v) for k, v in sets["nset"].items() if k != "ALL_NODES"},
        element_type=etype,
        surfaces={k: np.array(v, dtype=np.int64).reshape(-1, 2) for k, v in surfaces.items()},
    )
