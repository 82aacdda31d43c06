"""Device descriptions (data): actuator tables, the built-in catalogue, a lab's device files.

`get_device(name_or_path)` returns a built-in device or loads a user's TOML/JSON file;
`list_devices()` the built-in ones. A device names its forward model (`Device.forward`); loading
one is `smnet_cli.solver.bases.load_forward`.
"""

from __future__ import annotations

import difflib
import os
from pathlib import Path

from smnet_cli.devices.base import Actuator, Device
from smnet_cli.devices.catalog import BUILTIN, VARIANTS
from smnet_cli.errors import UsageError

__all__ = ["Actuator", "Device", "get_device", "list_devices"]


def list_devices() -> list[Device]:
    """The built-in devices, in a stable order (thermal, pneumatic, ionic3d, ionic2d)."""
    return [make() for make in BUILTIN.values()]


def get_device(name_or_path: str | os.PathLike | Device) -> Device:
    """A built-in device by name (or the `thermal-nl` variant), or a user's .toml/.json file."""
    if isinstance(name_or_path, Device):
        return name_or_path
    text = os.fspath(name_or_path)
    key = text.strip().lower()
    if key in BUILTIN:
        return BUILTIN[key]()
    if key in VARIANTS:
        return VARIANTS[key]()
    p = Path(text)
    if p.suffix.lower() in (".toml", ".json") or p.exists():
        from smnet_cli.devices.files import load_device_file

        return load_device_file(p)
    names = [*BUILTIN, *VARIANTS]
    close = difflib.get_close_matches(key, names, n=1)
    hint = f"did you mean {close[0]!r}? " if close else ""
    raise UsageError(
        f"unknown device {text!r}",
        hint=hint + f"built-in: {', '.join(names)}; or give a device file (.toml/.json)",
    )
