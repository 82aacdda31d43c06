"""Shipped models: `assets/models/<name>.onnx`, listed with their sha256 in `manifest.json`.

`--mech NAME` resolves here. The manifest (written by `add_to_manifest`) is

    {"schema": "smnet-models", "models": {"thermal": {"file": "thermal.onnx", "sha256": "...",
     "device": "thermal", "model": "anchored", "preset": ..., "data": ..., "epochs": ...,
     "wall_time_s": ..., "scores": {...}}, ...}}

and a file whose digest does not match its entry is refused (a truncated download or a stale copy
would otherwise give plausible-looking wrong commands).
"""

from __future__ import annotations

import json
import os
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from smnet_cli.errors import InputError, UsageError
from smnet_cli.io.digest import sha256_file

MODELS_DIR = Path(__file__).resolve().parents[1] / "assets" / "models"
MANIFEST_SCHEMA = "smnet-models"
MECHANISMS = ("thermal", "pneumatic", "ionic3d", "ionic2d")


def load_manifest(models_dir: str | os.PathLike = MODELS_DIR) -> dict[str, dict[str, Any]]:
    """name -> entry; an absent manifest means nothing is shipped (empty dict)."""
    path = Path(models_dir) / "manifest.json"
    if not path.is_file():
        return {}
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON ({exc})", path) from None
    models = doc.get("models") if isinstance(doc, dict) else None
    if not isinstance(models, dict):
        raise InputError("expected an object with a 'models' table", path)
    return models


def shipped_names(models_dir: str | os.PathLike = MODELS_DIR) -> list[str]:
    """Names whose manifest entry has its file present."""
    d = Path(models_dir)
    return sorted(
        n for n, e in load_manifest(d).items() if (d / e.get("file", f"{n}.onnx")).is_file()
    )


def resolve_shipped(name: str, models_dir: str | os.PathLike = MODELS_DIR) -> Path:
    """The verified path of shipped model `name`, or a one-line error naming what is shipped."""
    d = Path(models_dir)
    manifest = load_manifest(d)
    available = shipped_names(d)
    listing = ", ".join(available) if available else "none yet"
    if name not in manifest:
        import difflib

        close = difflib.get_close_matches(name, [*MECHANISMS, *manifest], n=1)
        guess = f"did you mean {close[0]!r}? " if close and close[0] != name else ""
        raise UsageError(
            f"--mech {name}: no shipped model for {name!r} (shipped: {listing})",
            hint=guess + ("or " if guess else "") + "pass --model MODEL.onnx (from smnet export)",
        )
    entry = manifest[name]
    path = d / entry.get("file", f"{name}.onnx")
    if not path.is_file():
        raise InputError(
            f"shipped model for {name!r} is listed in the manifest but missing (shipped: {listing})",
            path,
            hint="reinstall smnet-cli, or pass --model MODEL.onnx",
        )
    expected = entry.get("sha256")
    if not expected:
        raise InputError(f"manifest entry {name!r} has no sha256", d / "manifest.json")
    actual = sha256_file(path)
    if actual != expected:
        raise InputError(
            f"sha256 mismatch: {actual[:12]}... but the manifest says {expected[:12]}... "
            "(corrupt or replaced file)",
            path,
            hint="reinstall smnet-cli, or pass --model MODEL.onnx",
        )
    return path


def add_to_manifest(
    onnx_path: str | os.PathLike,
    name: str,
    info: dict[str, Any] | None = None,
    models_dir: str | os.PathLike = MODELS_DIR,
) -> dict[str, Any]:
    """Record `onnx_path` (already copied into `models_dir`) under `name`; returns the entry.

    The digest and the model's own metadata (device, model, scores) are filled in here so that
    the manifest cannot disagree with the file.
    """
    from smnet_cli.atomic import atomic_open
    from smnet_cli.runtime.metadata import read_metadata
    from smnet_cli.runtime.session import create_session

    d, p = Path(models_dir), Path(onnx_path)
    if p.resolve().parent != d.resolve():
        raise UsageError(f"{p}: copy the model into {d} first")
    meta = read_metadata(create_session(p), p)
    entry = {
        "file": p.name,
        "sha256": sha256_file(p),
        "bytes": p.stat().st_size,
        "device": meta.device_name,
        "model": meta.model_name,
        "config": meta.config,
        "scores": meta.scores,
        "versions": meta.versions,
        "added": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        **(info or {}),
    }
    manifest = load_manifest(d)
    manifest[name] = entry
    with atomic_open(d / "manifest.json", force=True) as f:
        json.dump({"schema": MANIFEST_SCHEMA, "models": manifest}, f, indent=2, sort_keys=True)
        f.write("\n")
    return entry
