"""The shipped forward models of the built-in devices (`assets/bases/*.npz`), sha256-checked.

`load_forward(device)` returns a device's `ForwardModel` (its shipped basis, checked against
`assets/bases/manifest.json`, or the `.npz` its device file names); `checking_forward(device)` the
model its answers are checked through (a per-sample FEA variant is checked through its base's
linear basis, with a note saying so). `smnet devices build` (the `sim` extra) rewrites the bases.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from smnet_cli.devices import Device, get_device
from smnet_cli.errors import InputError
from smnet_cli.io.digest import sha256_file
from smnet_cli.solver.forward import ForwardModel

BASES_DIR = Path(__file__).resolve().parents[1] / "assets" / "bases"


def _manifest(folder: Path) -> dict:
    path = folder / "manifest.json"
    if not path.exists():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"corrupt manifest ({exc.msg})", path, exc.lineno) from None


def checking_forward(device_or_name: str | Device) -> tuple[ForwardModel, str | None]:
    """The forward model to check answers with, and a note when it is not the device's own.

    A device simulated per sample (`thermal-nl`) has no basis; its answers are checked through the
    linear basis of the device it is a variant of (its first-order model), and the note says so.
    """
    device = device_or_name if isinstance(device_or_name, Device) else get_device(device_or_name)
    base = device.extra.get("variant_of")
    if device.forward is None and base:
        note = (
            f"{device.name} has no linear basis: its answers are checked through the basis of "
            f"{base}, its first-order (linear) model"
        )
        return load_forward(base), note
    return load_forward(device), None


def load_forward(
    device_or_name: str | os.PathLike | Device, folder: Path | None = None
) -> ForwardModel:
    """The forward model of a device: its shipped basis (sha256-checked) or its own .npz file.

    Also accepts the path of a ForwardModel .npz directly.
    """
    if not isinstance(device_or_name, Device) and os.fspath(device_or_name).endswith(".npz"):
        return ForwardModel.load(device_or_name)
    device = get_device(device_or_name)
    if device.forward is None:
        hint = "give a forward model with --forward FILE.npz (smnet fit-forward makes one)"
        if device.extra.get("variant_of"):
            hint = (
                f"{device.name} is simulated per sample (smnet simulate {device.name}); "
                f"the linear basis of {device.extra['variant_of']} is its first-order model"
            )
        raise InputError(f"device {device.name!r} has no shipped forward model", hint=hint)
    if device.forward.endswith(".npz"):
        model = ForwardModel.load(device.forward)
    else:
        folder = Path(folder or BASES_DIR)
        path = folder / f"{device.forward}.npz"
        entry = _manifest(folder).get(device.forward)
        rebuild = f"rebuild it with: smnet devices build {device.forward}"
        if not path.exists() or entry is None:
            raise InputError(
                f"no shipped forward model {device.forward!r} in {folder}",
                hint=rebuild + " (needs the sim extra)",
            )
        if sha256_file(path) != entry.get("sha256"):
            raise InputError(
                "sha256 does not match assets/bases/manifest.json (corrupted file)",
                path,
                hint=rebuild,
            )
        model = ForwardModel.load(path)
    if model.n_actuators != device.n_actuators:
        raise InputError(
            f"forward model has {model.n_actuators} actuators, device {device.name!r} has "
            f"{device.n_actuators}",
            device.forward,
        )
    return model
