"""Forward models: commands -> the surface the device takes.

A linear forward model is a response basis, X(c) = X0 + sum_a c_a B_a, one FEA solve per actuator.
Shipped bases (built-in devices) and surrogates fitted from a lab's data (`smnet fit-forward`) share
this class and the `.npz` layout:

    rest   (n_nodes, 3)          float32  undeformed surface nodes, metres
    basis  (n_act, n_nodes, 3)   float32  displacement per unit command
    meta   ()                    str      JSON: device, command_range, mesh/solver notes, ...
    quad   (n_pairs, n_nodes, 3) float32  optional second-order terms (nonlinear surrogates)
    quad_pairs (n_pairs, 2)      int32    actuator index pairs (a, b) of those terms
"""

from __future__ import annotations

import functools
import json
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from smnet_cli.errors import InputError


@dataclass
class ForwardModel:
    rest: np.ndarray  # (n, 3)
    basis: np.ndarray  # (A, n, 3)
    meta: dict[str, Any] = field(default_factory=dict)
    quad: np.ndarray | None = None  # (P, n, 3)
    quad_pairs: np.ndarray | None = None  # (P, 2)

    @property
    def n_actuators(self) -> int:
        return int(self.basis.shape[0])

    @property
    def n_nodes(self) -> int:
        return int(self.rest.shape[0])

    @property
    def is_linear(self) -> bool:
        return self.quad is None

    def displacement(self, commands: np.ndarray) -> np.ndarray:
        """commands (A,) or (b, A) -> displacement (n, 3) or (b, n, 3)."""
        c = np.asarray(commands, dtype=np.float64)
        single = c.ndim == 1
        c = np.atleast_2d(c)  # (b, A)
        if c.shape[1] != self.n_actuators:
            raise InputError(
                f"commands have {c.shape[1]} columns, the forward model has {self.n_actuators} actuators"
            )
        # Products of one fixed shape, BLOCK rows (the last block zero-padded), never of the
        # batch's shape: BLAS picks its kernel (and so its summation order) by the shape, and
        # the last-bit differences flip some float32 roundings, so a `simulate --shard` trial
        # would differ from the same trial of the full run (4e-9 m). With one shape, every row
        # is summed the same way wherever it sits: shards are bit-identical, at gemm speed (a
        # product per trial costs ~10x on a batch of 256).
        d = _blocked(c, self._flat64)  # (b, n*3) float64, rounded once below
        if self.quad is not None:
            pa, pb = self.quad_pairs[:, 0], self.quad_pairs[:, 1]
            d += _blocked(c[:, pa] * c[:, pb], self._quad64)  # (b, P) @ (P, n*3)
        d = d.astype(np.float32).reshape(-1, self.n_nodes, 3)
        return d[0] if single else d

    @functools.cached_property
    def _flat64(self) -> np.ndarray:
        return self.basis.reshape(self.n_actuators, -1).astype(np.float64)  # (A, n*3)

    @functools.cached_property
    def _quad64(self) -> np.ndarray:
        return self.quad.reshape(len(self.quad_pairs), -1).astype(np.float64)  # (P, n*3)

    def shape(self, commands: np.ndarray) -> np.ndarray:
        """commands (A,) or (b, A) -> deformed surface (n, 3) or (b, n, 3)."""
        return self.rest + self.displacement(commands)

    def save(self, path: str | os.PathLike) -> None:
        arrays = {
            "rest": self.rest.astype(np.float32),
            "basis": self.basis.astype(np.float32),
            "meta": np.array(json.dumps(self.meta)),
        }
        if self.quad is not None:
            arrays["quad"] = self.quad.astype(np.float32)
            arrays["quad_pairs"] = self.quad_pairs.astype(np.int32)
        with open(path, "wb") as f:  # a file object: np.savez would append .npz to a tmp name
            np.savez_compressed(f, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> ForwardModel:
        try:
            z = np.load(path, allow_pickle=False)
        except FileNotFoundError:
            raise InputError("no such file", path) from None
        except (OSError, ValueError) as exc:
            raise InputError(f"not a forward-model .npz ({exc})", path) from None
        with z:
            if "rest" not in z or "basis" not in z:
                raise InputError(
                    "not a forward model: needs arrays 'rest' and 'basis'",
                    path,
                    hint="make one with smnet fit-forward",
                )
            rest, basis, quad, pairs, meta = (_array(z, k, path) for k in _ARRAYS)
        meta = _meta(meta, path)
        for name, a in (("rest", rest), ("basis", basis), ("quad", quad), ("quad_pairs", pairs)):
            if a is not None and a.dtype.kind not in "fiu":
                raise InputError(
                    f"array {name!r} holds {a.dtype} values, not numbers",
                    path,
                    hint="make the forward model with smnet fit-forward",
                )
        if rest.ndim != 2 or rest.shape[1] != 3 or basis.shape[1:] != rest.shape:
            raise InputError(f"inconsistent shapes rest {rest.shape}, basis {basis.shape}", path)
        for name, a in (("rest", rest), ("basis", basis), ("quad", quad)):
            if a is not None and not np.isfinite(a).all():  # every shape made from it: NaN
                raise InputError(
                    f"array {name!r} holds NaN or infinite values",
                    path,
                    hint="fit the forward model again with smnet fit-forward on finite trials",
                )
        return cls(rest=rest, basis=basis, meta=meta, quad=quad, quad_pairs=pairs)


_ARRAYS = ("rest", "basis", "quad", "quad_pairs", "meta")
BLOCK = 32  # rows per product: a multiple of every BLAS micro-kernel's row count


def _blocked(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a (m, k) @ b (k, n) as products of BLOCK rows each (see ForwardModel.displacement)."""
    out = np.empty((a.shape[0], b.shape[1]))
    pad = np.zeros((BLOCK, a.shape[1]))
    for s in range(0, a.shape[0], BLOCK):
        rows = a[s : s + BLOCK]
        if len(rows) < BLOCK:
            pad[: len(rows)], pad[len(rows) :] = rows, 0.0
            rows = pad
        out[s : s + BLOCK] = (rows @ b)[: min(BLOCK, a.shape[0] - s)]
    return out


def _array(z, key: str, path) -> np.ndarray | None:
    """One array of the .npz; object arrays (pickles) are refused, never loaded."""
    if key not in z:
        return None
    try:
        return z[key]
    except ValueError:  # numpy: "Object arrays cannot be loaded when allow_pickle=False"
        raise InputError(
            f"array {key!r} holds Python objects (a pickle), which smnet never loads",
            path,
            hint="save plain numeric arrays (np.savez without dtype=object), or make the "
            "forward model with smnet fit-forward",
        ) from None


def _meta(meta: np.ndarray | None, path) -> dict:
    if meta is None:
        return {}
    try:
        out = json.loads(str(meta))
    except ValueError:
        out = None
    if not isinstance(out, dict):
        raise InputError(
            "array 'meta' is not a JSON object", path, hint="make one with smnet fit-forward"
        )
    return out
