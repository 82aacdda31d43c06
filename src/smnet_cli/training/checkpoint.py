"""Checkpoints: a plain dict saved atomically with `torch.save`, loaded with `weights_only=True`.

Fields (docs/architecture.md): `model_name`, `config` (the resolved model config), `state_dict`,
`device_spec`, `preprocess` (the training set's record), `scores`, `epoch`, `optimizer`, `seed`;
and, for an identical `--resume`, `scheduler`, `rng` (torch CPU/CUDA generator states), `train`
(the resolved training options), `history` (the metrics rows so far), `best_r2`; plus `format`,
`n_actuators`, `input_names`, `n_params`, `data` (the training set's absolute path),
`data_identity` and `versions` so a checkpoint explains itself.

Everything stored is a tensor or a JSON-like value, which is what `weights_only=True` accepts: a
checkpoint from a stranger cannot run code when it is loaded.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from smnet_cli.atomic import atomic_path
from smnet_cli.errors import InputError
from smnet_cli.specs import stored_config

FORMAT = "smnet-checkpoint"
FORMAT_VERSION = 1
REQUIRED = ("model_name", "config", "state_dict", "n_actuators")


def versions() -> dict[str, str]:
    import numpy

    from smnet_cli import __version__

    # str(): torch.__version__ is a TorchVersion, which weights_only loading refuses
    return {"smnet_cli": __version__, "torch": str(torch.__version__), "numpy": numpy.__version__}


def rng_state() -> dict[str, Any]:
    state = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any] | None) -> None:
    if not state:
        return
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_checkpoint(path: str | os.PathLike, payload: dict[str, Any]) -> Path:
    """Write `payload` (plus format/versions) atomically; an existing file is replaced."""
    missing = [k for k in REQUIRED if k not in payload]
    if missing:
        raise ValueError(f"checkpoint payload lacks {missing}")
    data = {"format": FORMAT, "format_version": FORMAT_VERSION, "versions": versions(), **payload}
    with atomic_path(path, force=True) as tmp, open(tmp, "wb") as f:
        sink = _Recorder(f)
        try:
            torch.save(data, sink)
        except RuntimeError:
            if sink.error is not None:  # a full disk: atomic_path names the checkpoint
                raise sink.error from None
            raise
    return Path(path)


class _Recorder:
    """The file `torch.save` writes through, keeping the OSError of a failed write: torch turns
    it into a RuntimeError ("unexpected pos ...") that says nothing of the disk."""

    def __init__(self, f):
        self.f, self.error = f, None

    def write(self, data) -> int:
        try:
            return self.f.write(data)
        except OSError as exc:
            self.error = self.error or exc
            raise

    def flush(self) -> None:
        self.f.flush()


def load_checkpoint(path: str | os.PathLike, map_location: str = "cpu") -> dict[str, Any]:
    """Load a checkpoint safely (`weights_only=True`); raise InputError naming what is wrong."""
    import pickle

    p = Path(path)
    if p.is_dir():
        for name in ("best.pt", "last.pt"):
            if (p / name).is_file():
                p = p / name
                break
        else:
            raise InputError("run folder has no best.pt or last.pt", p)
    if not p.is_file():
        raise InputError("no such checkpoint", p, hint="pass a .pt file or a run folder")
    with open(p, "rb") as f:
        magic = f.read(8)
    if magic.startswith(b"\x89HDF"):
        raise InputError(
            "is an HDF5 file, not a checkpoint",
            p,
            hint="the checkpoint comes first: smnet eval CHECKPOINT TRAIN.h5",
        )
    if not magic.startswith(b"PK"):  # torch.save writes a zip archive
        raise InputError("not a PyTorch checkpoint", p, hint="pass a best.pt or last.pt")
    try:
        data = torch.load(p, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        lines = [ln.strip() for ln in str(exc).splitlines() if "Unsupported" in ln]
        why = lines[0].split(" was not")[0] if lines else type(exc).__name__
        raise InputError(
            f"refusing to load: the file holds more than tensors and plain data ({why})",
            p,
            hint="checkpoints load with weights_only=True; re-save it with smnet train",
        ) from None
    except (RuntimeError, OSError, EOFError, ValueError) as exc:
        raise InputError(f"not a PyTorch checkpoint ({type(exc).__name__})", p) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(
            "not an smnet checkpoint (no 'format' field)",
            p,
            hint="pass a best.pt or last.pt written by smnet train",
        )
    if int(data.get("format_version", 0)) > FORMAT_VERSION:
        raise InputError(
            f"checkpoint format {data['format_version']} is newer than this smnet "
            f"({FORMAT_VERSION})",
            p,
            hint="upgrade smnet-cli",
        )
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise InputError(f"checkpoint lacks fields {missing}", p)
    # an older checkpoint's config may carry retired keys at their neutral values
    data["config"] = stored_config(str(data["model_name"]), dict(data["config"]))
    data["path"] = str(p)
    return data


def build_from_checkpoint(ckpt: dict[str, Any]):
    """The model of a loaded checkpoint, weights restored, in eval mode."""
    from smnet_cli.models.registry import build_model

    model = build_model(
        ckpt["model_name"], ckpt["config"], int(ckpt["n_actuators"]), ckpt.get("device_spec")
    )
    model.load_state_dict(ckpt["state_dict"])
    model.eval()
    return model
