"""Length units: names as they appear in FEA exports and on the command line -> metres.

Raw datasets store every length in metres; readers multiply by `length_factor(unit)` as they read.
"""

from __future__ import annotations

from smnet_cli.errors import InputError, UsageError

# metres per unit; keys are lower-case, spellings seen in COMSOL headers and typed by users
_FACTORS = {
    "m": 1.0,
    "meter": 1.0,
    "meters": 1.0,
    "metre": 1.0,
    "metres": 1.0,
    "km": 1e3,
    "dm": 1e-1,
    "cm": 1e-2,
    "mm": 1e-3,
    "um": 1e-6,
    "µm": 1e-6,
    "μm": 1e-6,  # Greek mu, as COMSOL writes it
    "micron": 1e-6,
    "microns": 1e-6,
    "nm": 1e-9,
    "in": 0.0254,
    "inch": 0.0254,
    "ft": 0.3048,
    "foot": 0.3048,
    "feet": 0.3048,
}

UNIT_NAMES = ("m", "cm", "mm", "um", "nm", "in", "ft")


def length_factor(unit: str, where: str | None = None, line: int | None = None) -> float:
    """Metres per `unit` ("mm" -> 0.001). Unknown units raise InputError (or UsageError)."""
    key = unit.strip().lower()
    if key in _FACTORS:
        return _FACTORS[key]
    msg = f"unknown length unit {unit!r}; expected one of {', '.join(UNIT_NAMES)}"
    if where is None:
        raise UsageError(msg, hint="e.g. --length-unit mm")
    raise InputError(msg, where, line)


def is_length_unit(unit: str) -> bool:
    return unit.strip().lower() in _FACTORS
