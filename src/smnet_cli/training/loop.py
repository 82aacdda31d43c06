"""The train loop: one code path for every model, on CPU, one GPU, or N processes under torchrun.

    summary = train(TrainOptions(data="train.h5", model="anchored", epochs=4))
    summary = resume("runs/anchored/exp")          # identical continuation from last.pt

A run folder `<project>/<model>/<name>` (auto-incremented: exp, exp2, ...) holds `config.json`
(every resolved option and the model config), `metrics.csv` (per epoch), `best.pt` (best test R2)
and `last.pt` (every epoch, with the optimiser), `learning_curve.png` and `summary.json`. With
`repeats` K > 1 each repeat (seeds seed..seed+K-1) has its own `seed<S>/` folder and
`summary.json` holds the mean and std over repeats. Only rank 0 writes or logs.

Identical continuation: the shuffle is a function of (seed, epoch), and a checkpoint carries the
optimiser, schedule and RNG states, so `resume` after epoch e produces the parameters an
uninterrupted run would have (bitwise on CPU).

Equal-budget comparisons: `time_budget` (minutes of training, evaluation excluded) stops a run
inside an epoch once spent, and a cosine schedule then decays over the minutes; `eval_every` adds
test evaluations inside epochs (metrics.csv rows with a fractional epoch), so even a model that
sees less than one epoch in its budget has an R2-against-minutes curve. Such runs depend on the
machine's speed, so they are not bitwise repeatable; rank 0's clock decides for every rank.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass, field, fields, replace
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
import torch

from smnet_cli import structure
from smnet_cli.atomic import forget_committed
from smnet_cli.errors import InputError, SmnetError, UsageError
from smnet_cli.evaluation import plots
from smnet_cli.evaluation.evaluate import predict
from smnet_cli.evaluation.metrics import Accumulator, scores
from smnet_cli.log import info
from smnet_cli.models.norms import FIXED_EVERY, FixedBatchNorm1d, recompute_batchnorm
from smnet_cli.options.train import TrainOptions, check_config, check_numbers
from smnet_cli.specs import get_spec, resolve_config, stored_config
from smnet_cli.structure.batches import Collate, Samples, TrainData, ensure_cache, iter_batches
from smnet_cli.training import distributed, optim, runs, shape
from smnet_cli.training.checkpoint import load_checkpoint, rng_state, save_checkpoint, set_rng_state
from smnet_cli.training.predictor import TorchPredictor


def resolved(opts: TrainOptions) -> TrainOptions:
    """The options with the model's defaults filled in and checked (a usage error otherwise)."""
    if not opts.model:
        raise UsageError("missing --model", hint="e.g. --model anchored (smnet train -h)")
    d = optim.defaults_for(opts.model, opts.optimizer)
    o = TrainOptions(**asdict(opts))
    for k in (
        "epochs",
        "batch_size",
        "lr",
        "optimizer",
        "scheduler",
        "weight_decay",
        "momentum",
    ):
        if getattr(o, k) is None:
            setattr(o, k, d[k])
    for k in ("epochs", "batch_size", "repeats"):
        if int(getattr(o, k)) < 1:
            raise UsageError(f"--{k.replace('_', '-')} must be at least 1")
    check_numbers(o)
    if o.lr <= 0:
        raise UsageError("--lr must be positive")
    for k in ("time_budget", "eval_every"):
        if getattr(o, k) is not None and getattr(o, k) <= 0:
            raise UsageError(f"--{k.replace('_', '-')} must be positive (minutes)")
    shape.check_loss(o.loss, o.shape_weight, o.targets)
    if o.scheduler not in optim.SCHEDULERS:
        raise UsageError(f"--scheduler {o.scheduler!r}", hint=f"choose one of {optim.SCHEDULERS}")
    return o


# ---------------------------------------------------------------------------------------------
def resolve_device(spec: str, dist: distributed.Dist):
    if spec == "auto":
        spec = "cuda" if torch.cuda.is_available() else "cpu"
    if spec.startswith("cuda"):
        if not torch.cuda.is_available():
            raise UsageError(
                "--accelerator cuda: no CUDA device is available",
                hint="use --accelerator cpu (or auto)",
            )
        if dist.enabled or spec == "cuda":
            return torch.device("cuda", dist.local_rank if dist.enabled else 0)
        return torch.device(spec)
    if spec != "cpu":
        raise UsageError(f"--accelerator {spec!r}", hint="use auto, cpu or cuda")
    return torch.device("cpu")


# ---------------------------------------------------------------------------------------------
def train(opts: TrainOptions, run_dir: str | os.PathLike | None = None) -> dict[str, Any]:
    """Train `opts.repeats` models; returns the run summary (also written as summary.json)."""
    if opts.data is not None:  # recorded absolute: --resume from another folder finds it
        opts = replace(opts, data=str(Path(opts.data).resolve()))
    return _run(resolved(opts), None if run_dir is None else Path(run_dir), resuming=False)


def resume(
    path: str | os.PathLike,
    epochs: int | None = None,
    device: str | None = None,
    threads: int | None = None,
    workers: int | None = None,
    time_budget: float | None = None,
    data: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Continue a run from its last.pt files (a run folder, a repeat folder or a last.pt);
    `data`: its training set where it is now (default: where the run recorded it)."""
    p = Path(path)
    folder = p.parent if p.is_file() else p
    for cand in (folder, folder.parent):
        if (cand / "config.json").is_file():
            folder = cand
            break
    else:
        raise InputError(
            "not a run folder (no config.json)",
            p,
            hint="pass runs/<model>/<name> as written by smnet train",
        )
    saved = runs.read_config(folder / "config.json", {f.name for f in fields(TrainOptions)})
    opts = TrainOptions(**saved["options"])
    if data is not None:  # the set moved: its identity is checked against the run's below
        opts.data = str(Path(data).resolve())
    elif not Path(opts.data or "").is_file():
        raise InputError(
            "the training set this run was trained on is not found",
            opts.data,
            hint="pass it: smnet train TRAIN.h5 --resume RUN",
        )
    for k, v in (
        ("epochs", epochs),
        ("device", device),
        ("threads", threads),
        ("workers", workers),
        ("time_budget", time_budget),
    ):
        if v is not None:
            setattr(opts, k, v)
    # The saved model config, not a re-derived one: the weights were made for exactly it.
    cfg = stored_config(opts.model, saved["model_config"])
    recorded = saved["data"].get("identity") if isinstance(saved.get("data"), dict) else None
    return _run(resolved(opts), folder, resuming=True, model_config=cfg, recorded=recorded)


def _run(
    o: TrainOptions,
    run_dir: Path | None,
    resuming: bool,
    model_config: dict | None = None,
    recorded: dict | None = None,
) -> dict[str, Any]:
    dist = distributed.from_env()
    device = resolve_device(o.device, dist)
    dist = distributed.setup(device.type)
    fresh: Path | None = None  # the run folder this call made (rank 0)
    try:
        if o.threads > 0:
            torch.set_num_threads(o.threads)
        elif dist.enabled and device.type == "cpu":
            local = int(os.environ.get("LOCAL_WORLD_SIZE", dist.world))
            torch.set_num_threads(max(1, (os.cpu_count() or 1) // local))
        data = TrainData.open(o.data)
        if resuming:
            _same_set(run_dir, recorded, data)
        init = _init_weights(o, data) if o.init and not resuming else None
        if init is not None:
            cfg = init["config"]  # the weights were made for exactly it
        elif model_config is None:
            cfg = resolve_config(o.model, o.config)
            check_config(o.model, cfg, get_spec(o.model).defaults)
            cfg = structure.prepare_config(o.model, cfg, data.info())
            if o.config:  # the defaults are known to fit; a --config value may not
                _check_size(o, cfg, data, device)
        else:
            cfg = model_config
        train_idx, test_idx = data.indices("train"), data.indices("test")
        if len(train_idx) == 0 or len(test_idx) == 0:
            raise InputError(
                f"needs train and test samples, found {len(train_idx)} and {len(test_idx)}",
                data.path,
                hint="re-run smnet preprocess with --test N",
            )
        if run_dir is None:  # rank 0 claims a fresh folder; the others learn its name
            made = runs.missing_parents(o.project, o.model)
            claimed = runs.new_run_dir(o.project, o.model, o.name) if dist.is_main else None
            run_dir = Path(
                distributed.broadcast_str(dist, None if claimed is None else str(claimed))
            )
            fresh = run_dir if dist.is_main else None
        if dist.is_main:
            run_dir.mkdir(parents=True, exist_ok=True)
            runs.write_json(
                run_dir / "config.json",
                {
                    "model": o.model,
                    "model_config": cfg,
                    "options": _plain_options(o),
                    "data": {
                        "path": str(data.path),
                        "identity": data.identity(),
                        "n_train": len(train_idx),
                        "n_test": len(test_idx),
                        "device": data.device,
                    },
                    "device": str(device),
                    "world_size": dist.world,
                    "effective_batch_size": o.batch_size * dist.world,
                },
            )
            info(f"Run folder {run_dir}")
        cache = ensure_cache(
            data,
            o.model,
            cfg,
            o.cache_dir,
            o.jobs,
            build=dist.is_main,
            wait_for=None if dist.is_main else 7200.0,
        )
        targets = _targets(o, data, cfg, dist) if o.targets else None
        distributed.barrier(dist)
        results = []
        for r in range(o.repeats):
            seed = o.seed + r
            out = run_dir if o.repeats == 1 else run_dir / f"seed{seed}"
            ckpt = None
            if resuming and (out / "last.pt").is_file():
                ckpt = load_checkpoint(out / "last.pt")
                _same_set(out, ckpt.get("data_identity"), data)
            if dist.is_main:
                out.mkdir(parents=True, exist_ok=True)
            idx = _limit(train_idx, o.limit_train, seed)
            if o.repeats > 1 and dist.is_main:
                info(f"Repeat {r + 1}/{o.repeats} (seed {seed}) -> {out}")
            weights = None if init is None else init["state_dict"]  # --init
            fit = (o, cfg, data, cache, idx, test_idx, out, seed, dist, device, ckpt, targets)
            results.append(_fit(*fit, weights))
        summary = runs.summarize(o, cfg, run_dir, results, len(train_idx), len(test_idx))
        if dist.is_main:
            runs.write_json(run_dir / "summary.json", summary)
        return summary
    except BaseException:
        if fresh is not None:  # a failed start (bad data, Ctrl-C before an epoch) leaves none
            runs.remove_unstarted(fresh, made)
        raise
    finally:
        distributed.cleanup(dist)


def _init_weights(o: TrainOptions, data: TrainData) -> dict[str, Any]:
    """The --init checkpoint, refused where its weights cannot start this run."""
    ckpt = load_checkpoint(o.init)
    where = ckpt["path"]
    if ckpt["model_name"] != o.model:
        raise UsageError(
            f"--init {where} holds model {ckpt['model_name']!r}, not {o.model!r}",
            hint=f"train --model {ckpt['model_name']}, or start from scratch without --init",
        )
    if o.config:
        raise UsageError(
            "--config with --init: the checkpoint's weights were made for its own config",
            hint="drop --config (the run takes the checkpoint's)",
        )
    spec = ckpt.get("device_spec") or {}
    if int(ckpt["n_actuators"]) != data.n_actuators or spec.get("name", data.device) != data.device:
        raise InputError(
            f"--init {where} was trained for {spec.get('name', '?')!r} with "
            f"{ckpt['n_actuators']} actuators; the training set is {data.device!r} with "
            f"{data.n_actuators}",
            data.path,
            hint="start from a checkpoint of the training set's device",
        )
    return ckpt


def _same_set(run: Path, recorded: Any, data: TrainData) -> None:
    """A resumed run continues on the set it was trained on, or not at all."""
    if not runs.same_data(recorded, data.identity()):
        raise InputError(
            f"not the training set {run} was trained on (its size, samples, seed, "
            "preprocessing or source differ)",
            data.path,
            hint="pass the run's own set where it is now: smnet train TRAIN.h5 --resume RUN",
        )


def _plain_options(o: TrainOptions) -> dict[str, Any]:
    """The options as plain data (a choice as its text), so checkpoints load with weights_only."""
    return {k: v.value if isinstance(v, Enum) else v for k, v in asdict(o).items()}


def _limit(train_idx: np.ndarray, n: int | None, seed: int) -> np.ndarray:
    """The first n of a seeded permutation (learning curves); all when n is None."""
    if n is None or n >= len(train_idx):
        return train_idx
    if n < 1:
        raise UsageError("--limit-train must be at least 1")
    perm = np.random.default_rng(seed).permutation(len(train_idx))[:n]
    return np.sort(train_idx[perm])


def _targets(o, data, cfg, dist):
    """(TrainData, its structure cache) of --targets: samples without labels, shape loss only."""
    tdata = TrainData.open(o.targets, labelled=False)
    if tdata.device != data.device or tdata.n_actuators != data.n_actuators:
        raise InputError(
            f"targets of device {tdata.device!r}, the training set is of {data.device!r}",
            tdata.path,
            hint="make the targets with smnet targets <the training set's device>",
        )
    shape.same_preprocessing(data.preprocess, tdata.preprocess, tdata.path)
    tcache = ensure_cache(
        tdata, o.model, cfg, o.cache_dir, o.jobs, build=dist.is_main,
        wait_for=None if dist.is_main else 7200.0,
    )  # fmt: skip
    return tdata, tcache


@dataclass
class _Run:
    """One training run (one seed): its fixed parts, made by `_set_up`, and what changes as it
    trains (`start`, `history`, `best`, `last_plot`)."""

    o: TrainOptions
    out: Path
    seed: int
    dist: distributed.Dist
    device: torch.device
    n_actuators: int
    model: Any  # the module itself: evaluation, checkpoints
    net: Any  # the module as trained (wrapped for DDP)
    opt: Any
    sched: Any
    clock: _Clock
    sampler: Any
    loader: Any
    train_set: Any
    objective: Any  # the shape loss (None: commands only)
    predictor: TorchPredictor
    test: Samples
    held_out: Samples | None  # the --targets test split (shape ratio only)
    bn_set: Samples  # the clouds BatchNorm's statistics are recomputed over
    base: dict[str, Any]  # the fields every checkpoint of the run carries
    start: int = 0  # epochs already done (a resumed run)
    history: list[dict[str, Any]] = field(default_factory=list)  # the metrics rows
    best: float = -math.inf  # the best row's key (test R2, or minus the shape ratio)
    last_plot: float = 0.0  # time.monotonic() of the last learning-curve plot
    steps: int = 0  # optimiser steps taken by this process (norm=fixed recomputes on them)

    @property
    def names(self) -> list[str]:
        return list(self.model.input_names)


def _fit(
    o, cfg, data, cache, train_idx, test_idx, out, seed, dist, device, ckpt, targets=None,
    init=None,
):  # fmt: skip
    """Train one seed from scratch, from `init` (a state dict: --init) or from `ckpt` (a
    last.pt: --resume); returns its result entry."""
    run = _set_up(o, cfg, data, cache, train_idx, test_idx, out, seed, dist, device, targets)
    if ckpt is not None:
        _restore(run, ckpt)
    elif init is not None:
        run.model.load_state_dict(init)
    run.last_plot = time.monotonic()
    _resume_clock(run)
    for epoch in range(run.start, o.epochs):
        if _epoch(run, epoch):
            break
    return {
        "seed": seed,
        "dir": str(out),
        "n_params": run.base["n_params"],
        "n_train": len(train_idx),
        "history": run.history,
    }


def _build(o, cfg, data, device):
    """The model on its device; a config value it cannot take is a usage error."""
    from smnet_cli.models.registry import build_model

    try:
        model = build_model(o.model, cfg, data.n_actuators, data.device_spec).to(device)
    except (ValueError, TypeError) as exc:  # a config value of the right type, out of range
        raise UsageError(
            f"--config: model {o.model!r} cannot be built with {o.config}: {exc}",
            hint="see the model's options in docs/models.md, or drop --config",
        ) from None
    if _has_fixed(model) and o.bn_clouds < 2:  # its statistics would never be taken
        raise UsageError(
            f"--bn-clouds {o.bn_clouds}: norm=fixed normalises by the statistics of the first "
            "--bn-clouds training clouds",
            hint="give --bn-clouds 2 or more (default 128), or --config norm=batch",
        )
    return model


def _check_size(o, cfg, data, device) -> None:
    """Refuse a model whose training would not fit in memory, counted on the meta device (no
    memory allocated) before the structure cache and the real build."""
    from smnet_cli.models.registry import build_model

    try:
        with torch.device("meta"):
            model = build_model(o.model, cfg, data.n_actuators, data.device_spec)
    except Exception:  # noqa: BLE001 - not buildable on meta: the real build says why
        return
    n = sum(p.numel() for p in model.parameters())
    need = 16 * n  # float32 weights, their gradients and two optimiser moments
    have = _memory_bytes(device)
    if have and need > have:
        raise UsageError(
            f"--config {' '.join(f'{k}={v}' for k, v in o.config.items())}: model {o.model!r} "
            f"would have {n:.3g} parameters, {need / 2**30:.3g} GiB to train, more than the "
            f"{have / 2**30:.3g} GiB of {device}",
            hint="choose smaller widths, counts or sizes with --config",
        )


def _memory_bytes(device) -> int | None:
    """The device's total memory (RAM for the CPU), or None when unknown."""
    try:
        if device.type == "cuda":
            return int(torch.cuda.get_device_properties(device).total_memory)
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError, RuntimeError):
        return None


def _loader(o, dist, train_set, seed):
    """(sampler, DataLoader) of the training samples, shuffled as a function of (seed, epoch)."""
    from torch.utils.data import DataLoader

    sampler = distributed.sampler(dist, len(train_set), seed)
    loader = DataLoader(
        train_set,
        batch_size=o.batch_size,
        sampler=sampler,
        collate_fn=Collate(o.model),
        num_workers=o.workers,
        # a last batch of one sample crashes BatchNorm in training mode; dropping it loses nothing,
        # since the shuffle puts those samples into full batches in other epochs
        drop_last=len(sampler) % o.batch_size == 1 and len(sampler) > o.batch_size,
    )
    return sampler, loader


def _set_up(o, cfg, data, cache, train_idx, test_idx, out, seed, dist, device, targets) -> _Run:
    """The model (seeded), optimiser, loader, schedule and clock of a fresh run."""
    torch.manual_seed(seed)
    model = _build(o, cfg, data, device)
    n_params = int(sum(p.numel() for p in model.parameters()))
    net = distributed.wrap(dist, model, device)
    opt = optim.make_optimizer(o.optimizer, model.parameters(), o.lr, o.momentum, o.weight_decay)
    objective = None
    train_set = Samples(data, cache, train_idx)
    if o.loss != "commands":
        objective = shape.ShapeObjective.for_data(data, o.forward, device)
        if targets is not None:  # its train split joins the labelled trials
            train_set = shape.Mixed(train_set, Samples(*targets, targets[0].indices("train")))
    sampler, loader = _loader(o, dist, train_set, seed)
    # a budgeted run's cosine decays over its minutes (or its epochs, whichever ends first)
    clock = _Clock(0.0, o.time_budget, o.eval_every)
    sched = optim.make_scheduler(o.scheduler, opt, len(loader) * o.epochs, lambda: clock.agreed)
    base = {
        "model_name": o.model,
        "config": cfg,
        "n_actuators": data.n_actuators,
        "input_names": list(model.input_names),
        "device_spec": data.device_spec,
        "preprocess": data.preprocess,
        "seed": seed,
        "train": _plain_options(o),
        "data": str(data.path.resolve()),
        "data_identity": data.identity(),
        "n_params": n_params,
    }
    return _Run(
        o=o, out=out, seed=seed, dist=dist, device=device, n_actuators=data.n_actuators,
        model=model, net=net, opt=opt, sched=sched, clock=clock, sampler=sampler,
        loader=loader, train_set=train_set, objective=objective,
        predictor=TorchPredictor(model, device, o.model, cfg),
        test=Samples(data, cache, test_idx),
        held_out=None if targets is None else Samples(*targets, targets[0].indices("test")),
        bn_set=Samples(data, cache, train_idx[: max(0, o.bn_clouds)]), base=base,
    )  # fmt: skip


def _restore(run: _Run, ckpt: dict[str, Any]) -> None:
    """Weights, optimiser, schedule, RNG states and history from a last.pt."""
    run.model.load_state_dict(ckpt["state_dict"])
    run.opt.load_state_dict(ckpt["optimizer"])
    run.sched.load_state_dict(ckpt["scheduler"])
    set_rng_state(ckpt.get("rng"))
    run.start, run.history = int(ckpt["epoch"]), list(ckpt["history"])
    run.best = float(ckpt["best_r2"])
    if run.dist.is_main:
        info(f"Resuming {run.out} after epoch {run.start}")


def _resume_clock(run: _Run) -> None:
    """The clock at the training seconds of the history; a spent budget leaves nothing to do."""
    clock = run.clock
    clock.spent = clock.last_row = float(sum(r["train_s"] for r in run.history))
    # from the history alone (not the running clock), so every rank starts from the same rate
    clock.agreed = 0.0 if clock.budget is None else min(1.0, clock.spent / clock.budget)
    if clock.over():
        if run.dist.is_main:
            info(f"{run.out}: its time budget of {run.o.time_budget:g} min is spent; nothing to do")
        run.start = run.o.epochs


def _epoch(run: _Run, epoch: int) -> bool:
    """Train one epoch, with the evaluations due inside it and the row at its end; True when
    the time budget ran out in it (the run stops)."""
    o, clock, n = run.o, run.clock, len(run.loader)
    run.sampler.set_epoch(epoch)
    run.net.train()
    acc = Accumulator(run.n_actuators)
    clock.start()
    stop = False
    with runs.epoch_bar(f"epoch {epoch + 1}/{o.epochs}", n, run.dist.is_main) as tick:
        for step, (idx, batch, target) in enumerate(run.loader):
            value, pred = _step(run, idx, batch, target, epoch, step)
            lab = np.isfinite(target).all(axis=1)  # (B,) targets have no labels to score
            acc.update(target[lab], pred.detach().float().cpu().numpy()[lab])
            tick(value)
            if step + 1 == n:
                break
            stop, due = _agree(run.dist, run.device, clock)  # every rank decides alike
            if stop:
                break
            if due:  # an evaluation inside the epoch: a point of the R2-vs-minutes curve
                _record(run, round(epoch + (step + 1) / n, 4), acc, None)
                acc = Accumulator(run.n_actuators)
    at = epoch + 1 if not stop else round(epoch + (step + 1) / n, 4)
    _record(run, at, acc, epoch + 1, final=stop or epoch + 1 == o.epochs)
    if stop and run.dist.is_main:
        info(f"time budget of {o.time_budget:g} min spent in epoch {epoch + 1}")
    return stop


def _step(run: _Run, idx, batch, target, epoch: int, step: int) -> tuple[float, torch.Tensor]:
    """One optimiser step on a batch: (the loss, the (B, A) predictions)."""
    o = run.o
    x = {n: torch.as_tensor(batch[n]).to(run.device, non_blocking=True) for n in run.names}
    y = torch.as_tensor(target).to(run.device)
    if run.steps % FIXED_EVERY == 0 and _has_fixed(run.model) and len(run.bn_set):
        # norm=fixed normalises by statistics of the fixed clouds: keep them near the weights
        recompute_batchnorm(run.model, _bn_batches(run))
    run.steps += 1
    pred = run.net(**x)  # (B, A)
    loss = shape.batch_loss(o, pred, y, idx, run.train_set, run.objective)
    run.opt.zero_grad(set_to_none=True)
    loss.backward()
    run.opt.step()
    run.sched.step()
    value = float(loss.item())
    if not math.isfinite(value):
        raise SmnetError(
            f"the loss became {value} at epoch {epoch + 1}, step {step + 1}",
            hint=f"lower --lr (now {o.lr:g}) or try --optimizer adamw",
        )
    return value, pred


def _record(
    run: _Run, at: float, acc: Accumulator, done_epochs: int | None, final: bool = False
) -> None:
    """Score the test split and write the row (rank 0), the clock paused meanwhile;
    `done_epochs` set: also write last.pt."""
    clock = run.clock
    t_train = clock.pause()
    acc_all = Accumulator(run.n_actuators)
    acc_all.load_state(distributed.all_reduce_sum(run.dist, acc.state(), run.device))
    if run.dist.is_main:
        _write_row(run, at, acc_all.result(), t_train, done_epochs, final)
    distributed.barrier(run.dist)
    run.net.train()
    clock.start()


def _agree(dist, device, clock: _Clock) -> tuple[bool, bool]:
    """(budget spent, evaluation due) as rank 0's clock says, the same on every rank."""
    if clock.budget is None and clock.every is None:
        return False, False
    flags = np.array([clock.over(), clock.eval_due(), clock.fraction()], dtype=np.float64)
    if dist.enabled:
        flags = distributed.broadcast_array(dist, flags, device)
    clock.agreed = float(flags[2])  # the schedule reads this, so all ranks step the same rate
    return bool(flags[0]), bool(flags[1])


def _has_fixed(model) -> bool:
    return any(isinstance(m, FixedBatchNorm1d) for m in model.modules())


def _bn_batches(run: _Run):
    """The first --bn-clouds training clouds in batches of the training size, at least 2, as
    tensors (a trailing batch of one cloud is left out: BatchNorm cannot take its statistics, and
    norm=fixed's normalised cloud means need two clouds in every batch)."""
    for i, batch, _ in iter_batches(run.bn_set, run.o.model, max(2, run.o.batch_size)):
        if len(i) > 1:
            yield {n: torch.as_tensor(batch[n]).to(run.device) for n in run.names}


def _write_row(run: _Run, at, tr, t_train, done_epochs, final) -> None:
    """Rank 0: evaluate, append the metrics row, write best.pt (if better), last.pt (at an
    epoch's end), metrics.csv and the learning curve."""
    t1 = time.perf_counter()
    te, shaped = _evaluate(run)
    t_eval = time.perf_counter() - t1
    row = _metrics_row(run, at, tr, te, shaped, t_train, t_eval)
    run.history.append(row)
    _log_row(run, row, shaped)
    _save_checkpoints(run, at, tr, te, shaped, done_epochs)
    runs.write_metrics(run.out / "metrics.csv", run.history)
    # once a row is scored the run folder is a result (best.pt, metrics.csv; with an epoch's
    # last.pt also a state for --resume): a stop signal (Ctrl-C, SLURM's SIGTERM) must keep it,
    # not remove it with the outputs a stopped command leaves behind. An epoch of a large set
    # can take an hour on a CPU, so the evaluations inside it (--eval-every) count too; the
    # plot of those rows stays with them.
    _plot(run, final)
    forget_committed()


def _evaluate(run: _Run) -> tuple[dict[str, float], dict[str, float]]:
    """(test scores, shape ratios) at the current weights, BatchNorm's statistics recomputed
    first (those eval mode, best.pt and last.pt will use)."""
    bs = max(run.o.batch_size, 16)
    if len(run.bn_set):
        recompute_batchnorm(run.model, _bn_batches(run))
    ev = predict(run.predictor, run.test, bs)
    te = scores(ev.y_true, ev.y_pred)
    shaped = {}  # the shape ratio on held-out samples: what a shape-loss run is chosen by
    if run.objective is not None:
        shaped["test_shape"] = shape.mean_ratio(
            run.objective, run.predictor, run.test, bs, ev.y_pred
        )
        if run.held_out is not None and len(run.held_out):
            shaped["targets_shape"] = shape.mean_ratio(
                run.objective, run.predictor, run.held_out, bs
            )
    return te, shaped


def _metrics_row(run: _Run, at, tr, te, shaped, t_train, t_eval) -> dict[str, Any]:
    """One metrics.csv row: train and test scores, shape ratios, rate and times."""
    elapsed = (run.history[-1]["elapsed_s"] if run.history else 0.0) + t_train + t_eval
    return {
        "epoch": at,
        "train_loss": tr["mse"],
        "train_mae": tr["mae"],
        "train_r2": tr["r2"],
        "test_loss": te["mse"],
        "test_mae": te["mae"],
        "test_r2": te["r2"],
        **shaped,
        "lr": float(run.opt.param_groups[0]["lr"]),
        "train_s": t_train,
        "eval_s": t_eval,
        "elapsed_s": elapsed,
    }


def _log_row(run: _Run, row: dict[str, Any], shaped: dict[str, float]) -> None:
    extra = "".join(f"  {k} {v:.3f}" for k, v in shaped.items())
    info(
        f"epoch {row['epoch']:g}/{run.o.epochs}  train {row['train_loss']:.4g}  "
        f"test {row['test_loss']:.4g}  MAE {row['test_mae']:.4g}  R2 {row['test_r2']:.4f}{extra}"
        f"  ({row['train_s']:.1f}+{row['eval_s']:.1f} s, {run.clock.spent / 60:.1f} min trained)"
    )


def _save_checkpoints(run: _Run, at, tr, te, shaped, done_epochs: int | None) -> None:
    """best.pt when the row is the best so far, last.pt (with the optimiser) at an epoch's end."""
    sc = {"mse": te["mse"], "mae": te["mae"], "r2": te["r2"], "train_loss": tr["mse"], "epoch": at}
    sc.update(shaped)
    # best.pt: the best test R2, or with a shape loss the lowest held-out ratio (negated, so
    # that "higher is better" holds for the stored best either way)
    if shaped:
        key = -shaped.get("targets_shape", shaped["test_shape"])
    else:
        key = te["r2"]
    improved = key > run.best
    run.best = max(run.best, key)
    payload = {
        **run.base,
        "state_dict": run.model.state_dict(),
        "scores": sc,
        "epoch": done_epochs if done_epochs is not None else int(at),
        "history": run.history,
        "best_r2": run.best,
    }
    if improved:
        save_checkpoint(
            run.out / "best.pt", {**payload, "optimizer": None, "scheduler": None, "rng": None}
        )
    if done_epochs is not None:
        save_checkpoint(
            run.out / "last.pt",
            {
                **payload,
                "optimizer": run.opt.state_dict(),
                "scheduler": run.sched.state_dict(),
                "rng": rng_state(),
            },
        )


def _plot(run: _Run, final: bool) -> None:
    """The learning curve; it costs ~0.1 s: redrawn at most once a minute, and after the last
    epoch."""
    if final or time.monotonic() - run.last_plot > 60:
        title = f"{run.o.model} ({run.out.name}, seed {run.seed})"
        plots.learning_curve(run.history, run.out / "learning_curve.png", title=title)
        run.last_plot = time.monotonic()


class _Clock:
    """Training seconds (evaluation excluded) against --time-budget and --eval-every."""

    now = staticmethod(time.perf_counter)  # tests replace it with a fake clock

    def __init__(self, spent: float, budget_min: float | None, every_min: float | None):
        self.spent = float(spent)  # seconds trained up to the last pause
        self.budget = None if budget_min is None else 60.0 * budget_min
        self.every = None if every_min is None else 60.0 * every_min
        self.last_row = self.spent
        self.agreed = 0.0  # rank 0's fraction() at the last _agree
        self.t0 = self.now()

    def start(self) -> None:
        self.t0 = self.now()

    def pause(self) -> float:
        """Seconds trained since the last row (a row's train_s)."""
        self.spent += self.now() - self.t0
        self.t0 = self.now()
        dt, self.last_row = self.spent - self.last_row, self.spent
        return dt

    def total(self) -> float:
        return self.spent + (self.now() - self.t0)

    def fraction(self) -> float:
        """Share of the budget used (0 without one)."""
        return 0.0 if self.budget is None else min(1.0, self.total() / self.budget)

    def over(self) -> bool:
        return self.budget is not None and self.total() >= self.budget

    def eval_due(self) -> bool:
        return self.every is not None and self.total() - self.last_row >= self.every
