"""Run an exported model: prepared clouds -> structure -> onnxruntime -> commands clipped to range.

    pred = Predictor.load("model.onnx", threads=1)
    raw = pred.predict([cloud_a, cloud_b])          # (B, A) float32, unclipped
    commands, n_clipped = pred.clip(raw)            # (B, A), (B,)

Clouds are already in the model's normalised frame (see `runtime.scan.prepare` for a raw scan).
The structure (neighbours, levels, anchors) is computed per cloud with the same numpy code that
fed training, then collated and sent through the graph in batches: one session call per batch is
what makes 100 scans cost little more than one.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from smnet_cli.errors import InputError
from smnet_cli.runtime.metadata import ModelMeta, read_metadata
from smnet_cli.runtime.session import create_session

_ORT_DTYPES = {
    "tensor(float)": np.float32,
    "tensor(double)": np.float64,
    "tensor(int64)": np.int64,
    "tensor(int32)": np.int32,
    "tensor(bool)": np.bool_,
    "tensor(uint8)": np.uint8,
}


class Predictor:
    """An onnxruntime session plus the model's metadata."""

    def __init__(self, session, meta: ModelMeta, path: Path | None = None):
        self.session = session
        self.meta = meta
        self.path = path
        self._inputs = [(i.name, _ORT_DTYPES.get(i.type)) for i in session.get_inputs()]
        lo, hi = meta.command_range
        self.lo, self.hi = np.float32(lo), np.float32(hi)

    @classmethod
    def load(cls, path: str | os.PathLike, threads: int = 1) -> Predictor:
        p = Path(path)
        session = create_session(p, threads=threads)
        return cls(session, read_metadata(session, p), p)

    @property
    def n_actuators(self) -> int:
        return self.meta.n_actuators

    def structure(self, points: np.ndarray) -> dict[str, np.ndarray]:
        """The model's inputs for one prepared cloud (N, 3)."""
        from smnet_cli import structure

        return structure.compute(
            self.meta.model_name, self.meta.config, points, self.meta.device_spec
        )

    @property
    def model_name(self) -> str:
        return self.meta.model_name

    @property
    def config(self) -> dict:
        return self.meta.config

    def __call__(self, batch: dict[str, np.ndarray]) -> np.ndarray:
        """A collated batch (`structure.collate`) -> (B, A) raw commands.

        The predictor protocol of `evaluation.evaluate`, so `smnet eval` scores an ONNX model on
        exactly the batches a checkpoint is scored on.
        """
        feed = {}
        for name, dtype in self._inputs:
            if name not in batch:
                raise InputError(
                    f"the structure for {self.meta.model_name!r} gives no input {name!r}",
                    self.path,
                    hint="the model was exported by an incompatible smnet version",
                )
            arr = np.asarray(batch[name])
            feed[name] = np.ascontiguousarray(
                arr if dtype is None else arr.astype(dtype, copy=False)
            )
        (out,) = self.session.run([self.meta.output_name], feed)
        return np.asarray(out, dtype=np.float32)  # (B, A)

    def run(self, items: Sequence[dict[str, np.ndarray]]) -> np.ndarray:
        """Collate per-cloud structures, one session call -> (B, A) raw commands, checked."""
        from smnet_cli import structure

        out = self(structure.collate(self.meta.model_name, list(items)))
        if out.ndim != 2 or out.shape != (len(items), self.n_actuators):
            raise InputError(
                f"model output has shape {out.shape}, expected ({len(items)}, {self.n_actuators})",
                self.path,
            )
        if not np.isfinite(out).all():
            bad = int(np.flatnonzero(~np.isfinite(out).all(axis=1))[0])
            raise InputError(
                f"the model returned NaN/inf commands for cloud {bad} of the batch",
                self.path,
                hint="check the scan (degenerate or duplicate points); run with --debug",
            )
        return out

    def predict(
        self,
        clouds: Sequence[np.ndarray],
        batch_size: int = 32,
        advance: Callable[[int], None] | None = None,
    ) -> np.ndarray:
        """Prepared clouds (each (N_i, 3)) -> (B, A) raw commands, `batch_size` clouds per call."""
        out = np.zeros((len(clouds), self.n_actuators), dtype=np.float32)
        for start in range(0, len(clouds), max(1, batch_size)):
            chunk = clouds[start : start + batch_size]
            out[start : start + len(chunk)] = self.run([self.structure(c) for c in chunk])
            if advance is not None:
                advance(len(chunk))
        return out

    def clip(self, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Clip to the command range -> (commands, number of clipped entries per row)."""
        raw = np.asarray(raw, dtype=np.float32)
        clipped = np.clip(raw, self.lo, self.hi)
        return clipped, np.count_nonzero(clipped != raw, axis=-1)
