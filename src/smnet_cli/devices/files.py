"""A user's own device: a small TOML or JSON file with the fields of `Device.to_dict()`.

    name = "gripper"
    kind = "plate"                 # "cube" or "plate"
    size = 0.05                    # metres (cube edge or plate width)
    command_range = [-1.0, 1.0]
    fixed_points = [[0.0, 0.0, 0.0]]
    forward = "gripper_forward.npz"   # optional: a forward model file, relative to this file

    [[actuators]]
    name = "a0"
    centre = [0.01, 0.0, 0.0]
    normal = [0.0, 0.0, 1.0]       # optional: +z for plates, away from the origin for cubes

`index` is optional (the position in the list); if given it must be 0, 1, 2, ... in order. Every
fault is reported as `file: field: what is wrong`, with line numbers for syntax errors.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from smnet_cli.devices.base import Actuator, Device
from smnet_cli.errors import InputError

SUFFIXES = (".toml", ".json")
_HINT = "see docs/devices.md (user devices) for the fields"
# bounds past which a value is a typo, not a device: metres of a soft robot, a command's unit
MAX_METRES = 1e3
MAX_COMMAND = 1e6


def load_device_file(path: str | os.PathLike) -> Device:
    """Read and validate a device file; raise InputError naming the file and the field."""
    p = Path(path)
    if not p.is_file():
        raise InputError("no such device file", p, hint="check the path, or give a built-in name")
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise InputError("not a text file (expected TOML or JSON)", p, hint=_HINT) from None
    data = _parse(p, text)
    if not isinstance(data, dict):
        raise InputError("top level must be a table/object", p, hint=_HINT)
    return _validate(p, data)


def _parse(p: Path, text: str) -> Any:
    try:
        return _decode(p, text)
    except RecursionError:  # lists or tables nested thousands deep: no device is
        raise InputError("nested too deeply to be a device file", p, hint=_HINT) from None


def _decode(p: Path, text: str) -> Any:
    if p.suffix.lower() == ".json":
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"invalid JSON: {exc.msg}", p, exc.lineno, hint=_HINT) from None
    import tomllib

    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"\(at line (\d+), column \d+\)", str(exc))
        line = int(m.group(1)) if m else None
        if line is None and "end of document" in str(exc):
            line = text.count("\n") + (not text.endswith("\n"))
        msg = re.sub(r"\s*\(at (line \d+, column \d+|end of document)\)", "", str(exc))
        raise InputError(f"invalid TOML: {msg}", p, line, hint=_HINT) from None


def _vec3(p: Path, field: str, v: Any) -> tuple[float, float, float]:
    ok = isinstance(v, list | tuple) and len(v) == 3
    ok = ok and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
    if not ok or not all(math.isfinite(float(x)) and abs(x) <= MAX_METRES for x in v):
        raise InputError(
            f"{field}: expected 3 finite numbers (metres, at most {MAX_METRES:g}), found {v!r}",
            p,
            hint=_HINT,
        )
    return tuple(float(x) for x in v)


def _opt_int(p: Path, field: str, v: Any) -> int | None:
    if v is None:
        return None
    if not isinstance(v, int) or isinstance(v, bool):
        raise InputError(f"{field}: expected an integer, found {v!r}", p, hint=_HINT)
    return v


def _validate(p: Path, d: dict[str, Any]) -> Device:
    known = {
        "name",
        "kind",
        "size",
        "length_unit",
        "description",
        "command_range",
        "fixed_points",
        "forward",
        "extra",
        "actuators",
    }
    unknown = sorted(set(d) - known)
    if unknown:
        raise InputError(
            f"unknown field {unknown[0]!r}", p, hint=f"fields: {', '.join(sorted(known))}"
        )
    name = d.get("name")
    if not isinstance(name, str) or not name.strip():
        raise InputError("name: a non-empty string is required", p, hint=_HINT)
    kind = d.get("kind", "cube")
    if kind not in ("cube", "plate"):
        raise InputError(f"kind: expected 'cube' or 'plate', found {kind!r}", p, hint=_HINT)
    size = d.get("size", 1.0)
    if not isinstance(size, int | float) or isinstance(size, bool) or not 0 < size <= MAX_METRES:
        raise InputError(
            f"size: expected a positive number of metres, at most {MAX_METRES:g}, found {size!r}",
            p,
            hint="e.g. size = 0.05 (a 5 cm device)",
        )
    if d.get("length_unit", "m") != "m":
        raise InputError(
            "length_unit: device files are in metres ('m')",
            p,
            hint="convert centres, size and fixed points to metres",
        )
    rng = d.get("command_range", [-1.0, 1.0])
    if (
        not isinstance(rng, list)
        or len(rng) != 2
        or not all(
            isinstance(x, int | float) and not isinstance(x, bool) and abs(x) <= MAX_COMMAND
            for x in rng
        )
        or not rng[0] < rng[1]
    ):
        raise InputError(
            f"command_range: expected [low, high] with low < high, finite and at most "
            f"{MAX_COMMAND:g} in size, found {rng!r}",
            p,
            hint="e.g. command_range = [-1.0, 1.0]",
        )
    fixed = d.get("fixed_points", [])
    if not isinstance(fixed, list):
        raise InputError("fixed_points: expected a list of [x, y, z]", p, hint=_HINT)
    fixed_arr = np.array([_vec3(p, f"fixed_points[{i}]", v) for i, v in enumerate(fixed)])
    acts_in = d.get("actuators")
    if not isinstance(acts_in, list) or not acts_in:
        raise InputError(
            "actuators: a non-empty list of actuator tables is required",
            p,
            hint="TOML: one [[actuators]] table per actuator",
        )
    acts, names = [], set()
    for i, a in enumerate(acts_in):
        where = f"actuators[{i}]"
        if not isinstance(a, dict):
            raise InputError(f"{where}: expected a table/object", p, hint=_HINT)
        index = _opt_int(p, f"{where}.index", a.get("index", i))
        if index != i:
            raise InputError(
                f"{where}.index: expected {i} (actuators listed in index order), found {index}", p
            )
        aname = a.get("name", f"a{i}")
        if not isinstance(aname, str) or not aname or aname in names:
            raise InputError(
                f"{where}.name: expected a unique non-empty string, found {aname!r}", p
            )
        names.add(aname)
        if "centre" not in a:
            raise InputError(f"{where}.centre: required ([x, y, z] in metres)", p, hint=_HINT)
        centre = _vec3(p, f"{where}.centre", a["centre"])
        if a.get("normal") is not None:
            normal = np.array(_vec3(p, f"{where}.normal", a["normal"]))
        elif kind == "plate":
            normal = np.array([0.0, 0.0, 1.0])
        else:
            normal = np.array(centre)
        if np.linalg.norm(normal) == 0:
            raise InputError(f"{where}.normal: zero vector (give the outward normal)", p)
        ijk = a.get("ijk")
        if ijk is not None and (
            not isinstance(ijk, list) or len(ijk) != 3 or not all(isinstance(x, int) for x in ijk)
        ):
            raise InputError(f"{where}.ijk: expected 3 integers, found {ijk!r}", p)
        face = a.get("face")
        if face is not None and not isinstance(face, str):
            raise InputError(f"{where}.face: expected a string such as '+x', found {face!r}", p)
        acts.append(
            Actuator(
                index=i,
                name=aname,
                centre=centre,
                normal=tuple(float(x) for x in normal / np.linalg.norm(normal)),
                face=face,
                row=_opt_int(p, f"{where}.row", a.get("row")),
                col=_opt_int(p, f"{where}.col", a.get("col")),
                ijk=None if ijk is None else tuple(ijk),
            )
        )
    forward = d.get("forward")
    if forward is not None:
        if not isinstance(forward, str):
            raise InputError(
                f"forward: expected a file name or built-in basis, found {forward!r}", p
            )
        if forward.endswith(".npz"):
            forward = str((p.parent / forward).resolve())
    extra = d.get("extra", {})
    if not isinstance(extra, dict):
        raise InputError("extra: expected a table/object", p)
    return Device(
        name=name.strip(),
        actuators=acts,
        command_range=(float(rng[0]), float(rng[1])),
        kind=kind,
        size=float(size),
        description=str(d.get("description", "")),
        fixed_points=fixed_arr.reshape(-1, 3),
        forward=forward,
        extra=dict(extra, source_file=str(p)),
    )
