"""Devices as data: an actuator table, a command range, rest geometry, fixed points.

Everything downstream (simulate, preprocess alignment, the anchored model, invert's CSV, refine)
works from this description, never from a hard-coded actuator count. A built-in device and a
user's TOML/JSON file give the same `Device`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Actuator:
    """One actuator. `centre` and `normal` are in the device's rest frame (metres, unit vector)."""

    index: int
    name: str
    centre: tuple[float, float, float]
    normal: tuple[float, float, float]
    face: str | None = None  # e.g. "+x" for cube devices; None for plates
    row: int | None = None
    col: int | None = None
    ijk: tuple[int, int, int] | None = None  # cell index, for voxel devices (thermal, pneumatic)


@dataclass
class Device:
    """A shape-morphing device. `kind` is "cube" or "plate" (what a scan of it should look like)."""

    name: str
    actuators: list[Actuator]
    command_range: tuple[float, float] = (-1.0, 1.0)
    kind: str = "cube"
    size: float = 1.0  # characteristic edge length (cube edge, plate width), metres
    length_unit: str = "m"
    description: str = ""
    fixed_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    forward: str | None = None  # name of the shipped forward model (basis), if any
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def n_actuators(self) -> int:
        return len(self.actuators)

    @property
    def centres(self) -> np.ndarray:
        """(n_actuators, 3) actuator centres in the rest frame."""
        return np.array([a.centre for a in self.actuators], dtype=np.float64).reshape(-1, 3)

    @property
    def normals(self) -> np.ndarray:
        """(n_actuators, 3) outward unit normals."""
        return np.array([a.normal for a in self.actuators], dtype=np.float64).reshape(-1, 3)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able description (stored in datasets, checkpoints and ONNX metadata)."""
        return {
            "name": self.name,
            "kind": self.kind,
            "size": self.size,
            "length_unit": self.length_unit,
            "description": self.description,
            "command_range": list(self.command_range),
            "fixed_points": np.asarray(self.fixed_points, dtype=float).tolist(),
            "forward": self.forward,
            "extra": self.extra,
            "actuators": [
                {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(a).items()}
                for a in self.actuators
            ],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Device:
        acts = [
            Actuator(
                index=int(a["index"]),
                name=str(a["name"]),
                centre=tuple(float(x) for x in a["centre"]),
                normal=tuple(float(x) for x in a["normal"]),
                face=a.get("face"),
                row=None if a.get("row") is None else int(a["row"]),
                col=None if a.get("col") is None else int(a["col"]),
                ijk=None if a.get("ijk") is None else tuple(int(x) for x in a["ijk"]),
            )
            for a in d["actuators"]
        ]
        return cls(
            name=str(d["name"]),
            actuators=acts,
            command_range=tuple(float(x) for x in d.get("command_range", (-1.0, 1.0))),
            kind=str(d.get("kind", "cube")),
            size=float(d.get("size", 1.0)),
            length_unit=str(d.get("length_unit", "m")),
            description=str(d.get("description", "")),
            fixed_points=np.asarray(d.get("fixed_points", []), dtype=float).reshape(-1, 3),
            forward=d.get("forward"),
            extra=dict(d.get("extra", {})),
        )
