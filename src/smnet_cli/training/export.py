"""Checkpoint -> ONNX: one file, dynamic batch and point counts, metadata, parity-checked.

    report = export_onnx("runs/anchored/exp/best.pt", "model.onnx", ExportOptions(data=None))

Uses the default (dynamo) exporter with `external_data=False` (a single file) and writes the
runtime's metadata (`runtime/metadata.py`) into `metadata_props["smnet"]`. Before the file
appears, the graph is run in onnxruntime on held-out clouds (the test split of the training set
the checkpoint names, or `data`; synthetic clouds from the device's rest shape when neither can be
read) at two batch sizes and two point counts, and compared with torch: above `tolerance` the
export fails and no file is left. The file records no absolute path (`portable_metadata`: paths
relative to the working folder, else bare file names; the exporter's per-node stack traces are
dropped), so a shipped model says nothing about the machine it was built on.

Exporter pitfalls (docs/export.md, "Exporter pitfalls") live in the models: no FPS inside the graph,
eps >= 1e-7, no `.item()`; here: export in eval(), example batch >= 2 so no dimension is
specialised to 0/1, and every dimension marked dynamic (`Dim.AUTO`, which keeps the ones the
model fixes, like channel widths, static).
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from smnet_cli import __version__
from smnet_cli.atomic import atomic_path, check_output
from smnet_cli.errors import SmnetError, require
from smnet_cli.io.digest import sha256_file
from smnet_cli.options.export import ExportOptions
from smnet_cli.runtime.metadata import METADATA_KEY, ModelMeta


def software_versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {"smnet": __version__}
    for pkg in ("torch", "onnx", "onnxscript", "onnxruntime"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "absent"
    return out


def portable_path(path: str | os.PathLike | None, cwd: str | os.PathLike | None = None):
    """A path fit to ship: relative to `cwd` (default: the working folder) when inside it, else
    the bare file name. An absolute path names the build machine's folders, which mean nothing
    (and say too much) wherever the model is used."""
    if path is None:
        return None
    p = Path(os.path.abspath(path))
    base = Path(os.path.abspath(cwd if cwd is not None else os.getcwd()))
    try:
        return p.relative_to(base).as_posix()
    except ValueError:
        return p.name


def portable_metadata(meta: ModelMeta, cwd: str | os.PathLike | None = None) -> ModelMeta:
    """`meta` with every recorded file path made `portable_path` (the checkpoint, the training
    set, the raw dataset in the preprocessing record, the parity clouds' source)."""
    import copy

    meta = copy.deepcopy(meta)
    for key in ("checkpoint", "data"):
        if meta.source.get(key):
            meta.source[key] = portable_path(meta.source[key], cwd)
    src = (meta.preprocess or {}).get("source")
    if isinstance(src, dict) and src.get("path"):
        src["path"] = portable_path(src["path"], cwd)
    clouds = (meta.parity or {}).get("clouds")
    if isinstance(clouds, dict) and clouds.get("path"):
        old = str(clouds["path"])
        clouds["path"] = portable_path(old, cwd)
        if isinstance(clouds.get("detail"), str):  # "PATH: 4 of 200 held-out clouds"
            clouds["detail"] = clouds["detail"].replace(old, clouds["path"])
    return meta


STACK_TRACE = "pkg.torch.onnx.stack_trace"  # node metadata: the build machine's source paths


def drop_stack_traces(model) -> None:
    """Remove the exporter's per-node Python stack traces (`File "/abs/path/...", line N`) from
    an onnx_ir model: debugging aid of the export, absolute paths in a shipped file."""
    graph = getattr(model, "graph", None)
    if graph is None:
        return
    for g in [graph, *getattr(model, "functions", {}).values()]:
        for node in g.all_nodes():
            node.metadata_props.pop(STACK_TRACE, None)


def load_for_export(checkpoint: str | os.PathLike):
    """(model in eval mode, checkpoint dict) from a training checkpoint."""
    from smnet_cli.models.registry import build_model
    from smnet_cli.training.checkpoint import load_checkpoint

    ckpt = load_checkpoint(checkpoint)
    spec = ckpt["device_spec"]
    n_act = int(ckpt.get("n_actuators") or len(spec["actuators"]))
    model = build_model(ckpt["model_name"], ckpt["config"], n_act, spec)
    try:
        model.load_state_dict(ckpt["state_dict"])
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0]
        raise SmnetError(
            f"{checkpoint}: weights do not fit model {ckpt['model_name']!r} ({first})",
            hint="the checkpoint's config and state_dict disagree",
        ) from None
    return model.eval(), ckpt


def _batch(model_name: str, config: dict, clouds: list[np.ndarray], spec: dict) -> dict[str, Any]:
    from smnet_cli import structure

    return structure.collate(
        model_name, [structure.compute(model_name, config, c, spec) for c in clouds]
    )


def _torch_inputs(batch: dict[str, np.ndarray], names: list[str]):
    return {n: torch.from_numpy(np.ascontiguousarray(batch[n])) for n in names}


@contextlib.contextmanager
def _quiet_exporter():
    """The exporter logs to stdout and the root logger: keep stdout for data, stderr clean."""
    loggers = [
        logging.getLogger(n)
        for n in (
            "torch.onnx",
            "torch.export",
            "torch._dynamo",
            "torch.fx",
            "onnxscript",
            "onnx_ir",
        )
    ]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(sys.stderr):
            warnings.simplefilter("ignore")
            yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


def to_onnx_program(model, example: dict[str, Any]):
    """Run the dynamo exporter on keyword inputs `example` (ordered as model.input_names)."""
    from torch.export import Dim

    names = list(example)
    dynamic = {n: {d: Dim.AUTO for d in range(example[n].dim())} for n in names}
    with _quiet_exporter(), torch.no_grad():
        try:
            return torch.onnx.export(
                model,
                (),
                kwargs=example,
                dynamic_shapes=dynamic,
                input_names=names,
                output_names=["commands"],
                dynamo=True,
                external_data=False,
                optimize=True,
                verbose=False,
            )
        except Exception as exc:
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise SmnetError(
                f"ONNX export failed: {type(exc).__name__}: {msg}",
                hint="run with --debug for the exporter's trace",
            ) from exc


def parity(
    model,
    onnx_path: Path,
    model_name: str,
    config: dict,
    spec: dict,
    groups: list[list[np.ndarray]],
) -> float:
    """Max abs difference, torch vs onnxruntime, over batches of clouds."""
    from smnet_cli.runtime.session import create_session

    sess = create_session(onnx_path, threads=1)
    feeds = [i.name for i in sess.get_inputs()]
    worst = 0.0
    for clouds in groups:
        batch = _batch(model_name, config, clouds, spec)
        with torch.inference_mode():
            ref = model(**_torch_inputs(batch, model.input_names)).numpy()  # (B, A)
        (got,) = sess.run(["commands"], {n: np.ascontiguousarray(batch[n]) for n in feeds})
        if got.shape != ref.shape:
            raise SmnetError(f"ONNX output shape {got.shape} differs from torch's {ref.shape}")
        diff = np.abs(got.astype(np.float64) - ref)
        if not np.isfinite(diff).all():
            return float("inf")
        worst = max(worst, float(diff.max()))
    return worst


def export_onnx(
    checkpoint: str | os.PathLike,
    output: str | os.PathLike,
    opts: ExportOptions | None = None,
    *,
    log=lambda msg: None,
    **kw: Any,
) -> dict[str, Any]:
    """Export, check parity, write `output` atomically; returns a report (JSON-able). Keywords
    (`tolerance=1e-3`, ...) build the options, or replace some of `opts`."""
    o = ExportOptions(**kw) if opts is None else replace(opts, **kw)
    data, tolerance, n_clouds, force, seed = o.data, o.tolerance, o.n_clouds, o.force, o.seed
    require("torch", "train", "smnet export")
    require("onnxscript", "train", "the ONNX exporter")
    require("onnx", "train", "the ONNX exporter")
    from smnet_cli.runtime.clouds import reference

    out = check_output(output, force)
    t0 = time.perf_counter()
    model, ckpt = load_for_export(checkpoint)
    name, cfg, spec = ckpt["model_name"], ckpt["config"], ckpt["device_spec"]
    ref = reference(ckpt, data, n_clouds=max(3, n_clouds), seed=seed)
    clouds, source = ref.clouds, ref.source
    log(f"parity clouds: {source['kind']} ({source['detail']})")

    example = _torch_inputs(_batch(name, cfg, clouds[:2], spec), model.input_names)
    log(f"exporting {name} ({sum(p.numel() for p in model.parameters()):,} parameters)")
    program = to_onnx_program(model, example)

    versions = software_versions()
    meta = ModelMeta(
        model_name=name,
        config=cfg,
        device_spec=spec,
        command_range=tuple(float(x) for x in spec.get("command_range", (-1.0, 1.0))),
        n_actuators=len(spec["actuators"]),
        preprocess=ckpt.get("preprocess") or {},
        input_names=list(model.input_names),
        output_name="commands",
        scores=ckpt.get("scores") or {},
        versions=versions,
        source={
            "checkpoint": str(ckpt.get("path", checkpoint)),
            "checkpoint_sha256": sha256_file(ckpt.get("path", checkpoint)),
            "data": ckpt.get("data"),
            "epoch": ckpt.get("epoch"),
            "seed": ckpt.get("seed"),
        },
        geometry=ref.geometry(seed),
    )
    # batch sizes 1 and 3, point counts N and N - N/8: proves the dynamic axes really are dynamic
    n = min(len(c) for c in clouds)
    fewer = [
        c[np.random.default_rng(seed).permutation(len(c))[: max(8, n - n // 8)]] for c in clouds
    ]
    groups = [clouds[:1], clouds[:3], fewer[:3], clouds[3:]]
    groups = [g for g in groups if g]
    drop_stack_traces(program.model)
    with atomic_path(out, force) as tmp:
        meta.parity = {
            "tolerance": tolerance,
            "clouds": source,
            "batches": [len(g) for g in groups],
        }
        program.model.metadata_props[METADATA_KEY] = portable_metadata(meta).to_json()
        with _quiet_exporter():
            program.save(str(tmp), external_data=False)
        diff = parity(model, tmp, name, cfg, spec, groups)
        log(f"parity torch vs onnxruntime: max abs difference {diff:.3g} (tolerance {tolerance:g})")
        if not diff <= tolerance:
            raise SmnetError(
                f"parity check failed: max abs difference {diff:.3g} > tolerance {tolerance:g}",
                hint="no file written; see docs/invert.md (export pitfalls), or raise --tolerance",
            )
        meta.parity["max_abs_diff"] = diff
        program.model.metadata_props[METADATA_KEY] = portable_metadata(meta).to_json()
        with _quiet_exporter():
            program.save(str(tmp), external_data=False)
    return {
        "output": str(out),
        "bytes": out.stat().st_size,
        "model_name": name,
        "device": spec.get("name"),
        "max_abs_diff": diff,
        "tolerance": tolerance,
        "parity_clouds": source,
        "seconds": round(time.perf_counter() - t0, 2),
        "versions": versions,
    }
