"""onnxruntime sessions: one place that opens a model file, with a thread count and clear errors.

`intra_op_num_threads` defaults to 1: batch jobs run one process per core (SLURM arrays, `xargs -P`),
and one thread per session is what keeps them from oversubscribing the machine.
"""

from __future__ import annotations

import os
from pathlib import Path

from smnet_cli.errors import InputError, MissingDependencyError, UsageError


def create_session(path: str | os.PathLike, threads: int = 1, providers: list[str] | None = None):
    """An `onnxruntime.InferenceSession` on `path` (CPU unless `providers` says otherwise)."""
    try:
        import onnxruntime as ort
    except ImportError as exc:  # a core dependency: only a broken install gets here
        err = MissingDependencyError("onnxruntime", "", "running an ONNX model")
        err.hint = "pip install onnxruntime (a dependency of smnet-cli; reinstall it)"
        raise err from exc
    p = Path(path)
    if not p.is_file():
        raise InputError(
            "no such model file", p, hint="pass the path of an .onnx file from smnet export"
        )
    if threads < 1:
        raise UsageError(f"--threads {threads}: need at least 1")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(threads)
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.log_severity_level = 3  # errors only: ORT's warnings would clutter stderr in batch jobs
    try:
        return ort.InferenceSession(
            str(p), sess_options=opts, providers=providers or ["CPUExecutionProvider"]
        )
    except Exception as exc:  # onnxruntime raises its own Fail/InvalidProtobuf/... types
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(
            f"not a loadable ONNX model ({first})",
            p,
            hint="export the model again with smnet export",
        ) from None
