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

import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import torch

from smnet_cli import structure
from smnet_cli.atomic import forget_committed
from smnet_cli.errors import InputError, SmnetError, UsageError
from smnet_cli.evaluation import plots
from smnet_cli.evaluation.evaluate import predict
from smnet_cli.evaluation.metrics import Accumulator, scores
from smnet_cli.log import info, warn
from smnet_cli.models.norms import recompute_batchnorm
from smnet_cli.structure.batches import Collate, Samples, TrainData, ensure_cache, iter_batches
from smnet_cli.training import distributed, optim, runs, shape
from smnet_cli.training.checkpoint import load_checkpoint, rng_state, save_checkpoint, set_rng_state
from smnet_cli.training.predictor import TorchPredictor


@dataclass
class TrainOptions:
    data: str
    model: str
    config: dict[str, Any] = field(default_factory=dict)  # model options given by the user
    epochs: int | None = None  # None: the model's default (optim.py)
    batch_size: int | None = None  # per process
    lr: float | None = None
    optimizer: str | None = None
    scheduler: str | None = None
    weight_decay: float | None = None
    momentum: float | None = None
    seed: int = 0
    repeats: int = 1
    device: str = "auto"
    threads: int = 0  # 0: torch's default (divided among local DDP processes)
    limit_train: int | None = None
    time_budget: float | None = None  # minutes of training (evaluation excluded); then stop
    eval_every: float | None = None  # minutes of training between test evaluations in an epoch
    workers: int = 0
    jobs: int = 1  # processes for the structure cache
    loss: str = "commands"  # commands (label MSE), shape (the rest ratio), both (their sum)
    shape_weight: float = 1.0  # the shape term's weight
    forward: str | None = None  # the forward model for the shape loss (default: the device's)
    targets: str | None = None  # a training set without labels (smnet targets), shape loss only
    cache_dir: str | None = None
    # BatchNorm's statistics recomputed at the current weights over this many training clouds
    # before every evaluation and checkpoint (0: the running averages; models/norms.py says why)
    bn_clouds: int = 128
    project: str = "runs"
    name: str = "exp"

    def resolved(self) -> TrainOptions:
        d = optim.defaults_for(self.model, self.optimizer)
        o = TrainOptions(**asdict(self))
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
        if o.lr <= 0:
            raise UsageError("--lr must be positive")
        for k in ("time_budget", "eval_every"):
            if getattr(o, k) is not None and getattr(o, k) <= 0:
                raise UsageError(f"--{k.replace('_', '-')} must be positive (minutes)")
        shape.check_loss(o.loss, o.shape_weight, o.targets)
        if o.scheduler not in optim.SCHEDULERS:
            raise UsageError(
                f"--scheduler {o.scheduler!r}", hint=f"choose one of {optim.SCHEDULERS}"
            )
        return o


# ---------------------------------------------------------------------------------------------
def resolve_device(spec: str, dist: distributed.Dist):
    if spec == "auto":
        spec = "cuda" if torch.cuda.is_available() else "cpu"
    if spec.startswith("cuda"):
        if not torch.cuda.is_available():
            raise UsageError(
                "--device cuda: no CUDA device is available", hint="use --device cpu (or auto)"
            )
        if dist.enabled or spec == "cuda":
            return torch.device("cuda", dist.local_rank if dist.enabled else 0)
        return torch.device(spec)
    if spec != "cpu":
        raise UsageError(f"--device {spec!r}", hint="use auto, cpu or cuda")
    return torch.device("cpu")


# ---------------------------------------------------------------------------------------------
def train(opts: TrainOptions, run_dir: str | os.PathLike | None = None) -> dict[str, Any]:
    """Train `opts.repeats` models; returns the run summary (also written as summary.json)."""
    return _run(opts.resolved(), None if run_dir is None else Path(run_dir), resuming=False)


def resume(
    path: str | os.PathLike,
    epochs: int | None = None,
    device: str | None = None,
    threads: int | None = None,
    workers: int | None = None,
    time_budget: float | None = None,
) -> dict[str, Any]:
    """Continue a run from its last.pt files (a run folder, a repeat folder or a last.pt)."""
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
    saved = json.loads((folder / "config.json").read_text())
    opts = TrainOptions(**saved["options"])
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
    return _run(opts.resolved(), folder, resuming=True, model_config=saved["model_config"])


def _run(
    o: TrainOptions, run_dir: Path | None, resuming: bool, model_config: dict | None = None
) -> dict[str, Any]:
    from smnet_cli.specs import resolve_config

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
        cfg = model_config or structure.prepare_config(
            o.model, resolve_config(o.model, o.config), data.info()
        )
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
                    "options": asdict(o),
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
                if ckpt.get("data_identity") != data.identity() and dist.is_main:
                    warn(
                        f"{data.path} changed since {out} was trained: the continuation is "
                        "not identical"
                    )
            if dist.is_main:
                out.mkdir(parents=True, exist_ok=True)
            idx = _limit(train_idx, o.limit_train, seed)
            if o.repeats > 1 and dist.is_main:
                info(f"Repeat {r + 1}/{o.repeats} (seed {seed}) -> {out}")
            results.append(
                _fit(o, cfg, data, cache, idx, test_idx, out, seed, dist, device, ckpt, targets)
            )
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


def _fit(o, cfg, data, cache, train_idx, test_idx, out, seed, dist, device, ckpt, targets=None):
    from torch.utils.data import DataLoader

    from smnet_cli.models.registry import build_model

    torch.manual_seed(seed)
    try:
        model = build_model(o.model, cfg, data.n_actuators, data.device_spec).to(device)
    except (ValueError, TypeError) as exc:  # a config value of the right type, out of range
        raise UsageError(
            f"--config: model {o.model!r} cannot be built with {o.config}: {exc}",
            hint="see the model's options in docs/models.md, or drop --config",
        ) from None
    names = list(model.input_names)
    n_params = int(sum(p.numel() for p in model.parameters()))
    net = distributed.wrap(dist, model, device)
    opt = optim.make_optimizer(o.optimizer, model.parameters(), o.lr, o.momentum, o.weight_decay)
    objective = None
    train_set = Samples(data, cache, train_idx)
    if o.loss != "commands":
        objective = shape.ShapeObjective.for_data(data, o.forward, device)
        if targets is not None:  # its train split joins the labelled trials
            train_set = shape.Mixed(train_set, Samples(*targets, targets[0].indices("train")))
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
    # a budgeted run's cosine decays over its minutes (or its epochs, whichever ends first)
    clock = _Clock(0.0, o.time_budget, o.eval_every)
    sched = optim.make_scheduler(o.scheduler, opt, len(loader) * o.epochs, lambda: clock.agreed)
    test = Samples(data, cache, test_idx)
    start, history, best = 0, [], -math.inf
    if ckpt is not None:
        model.load_state_dict(ckpt["state_dict"])
        opt.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["scheduler"])
        set_rng_state(ckpt.get("rng"))
        start, history, best = int(ckpt["epoch"]), list(ckpt["history"]), float(ckpt["best_r2"])
        if dist.is_main:
            info(f"Resuming {out} after epoch {start}")
    base = {
        "model_name": o.model,
        "config": cfg,
        "n_actuators": data.n_actuators,
        "input_names": names,
        "device_spec": data.device_spec,
        "preprocess": data.preprocess,
        "seed": seed,
        "train": asdict(o),
        "data": str(data.path.resolve()),
        "data_identity": data.identity(),
        "n_params": n_params,
    }
    predictor = TorchPredictor(model, device, o.model, cfg)
    state = {"last_plot": time.monotonic(), "best": best}
    clock.spent = clock.last_row = float(sum(r["train_s"] for r in history))
    # from the history alone (not the running clock), so every rank starts from the same rate
    clock.agreed = 0.0 if clock.budget is None else min(1.0, clock.spent / clock.budget)
    if clock.over():
        if dist.is_main:
            info(f"{out}: its time budget of {o.time_budget:g} min is spent; nothing to do")
        start = o.epochs

    ctx = SimpleNamespace(
        o=o, out=out, seed=seed, model=model, opt=opt, sched=sched, predictor=predictor,
        test=test, base=base, history=history, state=state, objective=objective,
        held_out=None if targets is None else Samples(*targets, targets[0].indices("test")),
        bn_set=Samples(data, cache, train_idx[: max(0, o.bn_clouds)]), device=device,
    )  # fmt: skip

    def record(at: float, acc: Accumulator, done_epochs: int | None, final: bool = False) -> None:
        """Score the test split and write the row; `done_epochs` set: also write last.pt."""
        t_train = clock.pause()
        acc_all = Accumulator(data.n_actuators)
        acc_all.load_state(distributed.all_reduce_sum(dist, acc.state(), device))
        if dist.is_main:
            _write_row(ctx, at, acc_all.result(), t_train, clock.spent, done_epochs, final)
        distributed.barrier(dist)
        net.train()
        clock.start()

    for epoch in range(start, o.epochs):
        sampler.set_epoch(epoch)
        net.train()
        acc = Accumulator(data.n_actuators)
        clock.start()
        stop = False
        with runs.epoch_bar(f"epoch {epoch + 1}/{o.epochs}", len(loader), dist.is_main) as tick:
            for step, (idx, batch, target) in enumerate(loader):
                x = {n: torch.as_tensor(batch[n]).to(device, non_blocking=True) for n in names}
                y = torch.as_tensor(target).to(device)
                pred = net(**x)  # (B, A)
                loss = shape.batch_loss(o, pred, y, idx, train_set, objective)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                sched.step()
                value = float(loss.item())
                if not math.isfinite(value):
                    raise SmnetError(
                        f"the loss became {value} at epoch {epoch + 1}, step {step + 1}",
                        hint=f"lower --lr (now {o.lr:g}) or try --optimizer adamw",
                    )
                lab = np.isfinite(target).all(axis=1)  # (B,) targets have no labels to score
                acc.update(target[lab], pred.detach().float().cpu().numpy()[lab])
                tick(value)
                if step + 1 == len(loader):
                    break
                stop, due = _agree(dist, device, clock)  # every rank decides alike
                if stop:
                    break
                if due:  # an evaluation inside the epoch: a point of the R2-vs-minutes curve
                    record(round(epoch + (step + 1) / len(loader), 4), acc, None)
                    acc = Accumulator(data.n_actuators)
        at = epoch + 1 if not stop else round(epoch + (step + 1) / len(loader), 4)
        record(at, acc, epoch + 1, final=stop or epoch + 1 == o.epochs)
        if stop:
            if dist.is_main:
                info(f"time budget of {o.time_budget:g} min spent in epoch {epoch + 1}")
            break
    return {
        "seed": seed,
        "dir": str(out),
        "n_params": n_params,
        "n_train": len(train_idx),
        "history": history,
    }


def _agree(dist, device, clock: _Clock) -> tuple[bool, bool]:
    """(budget spent, evaluation due) as rank 0's clock says, the same on every rank."""
    if clock.budget is None and clock.every is None:
        return False, False
    flags = np.array([clock.over(), clock.eval_due(), clock.fraction()], dtype=np.float64)
    if dist.enabled:
        flags = distributed.broadcast_array(dist, flags, device)
    clock.agreed = float(flags[2])  # the schedule reads this, so all ranks step the same rate
    return bool(flags[0]), bool(flags[1])


def _bn_batches(ctx, o):
    """The first --bn-clouds training clouds in batches of the training size, as tensors (a
    trailing batch of one cloud is left out: BatchNorm cannot take its statistics)."""
    for i, batch, _ in iter_batches(ctx.bn_set, o.model, o.batch_size):
        if len(i) > 1:
            yield {n: torch.as_tensor(batch[n]).to(ctx.device) for n in ctx.model.input_names}


def _write_row(ctx, at, tr, t_train, train_total, done_epochs, final) -> None:
    """Rank 0: evaluate, append the metrics row, write best.pt (if better), last.pt (at an
    epoch's end), metrics.csv and the learning curve. `ctx`: the run's fixed parts (_fit)."""
    o, out, opt, history, state = ctx.o, ctx.out, ctx.opt, ctx.history, ctx.state
    t1 = time.perf_counter()
    bs = max(o.batch_size, 16)
    if len(ctx.bn_set):  # the statistics eval mode, best.pt and last.pt will use
        recompute_batchnorm(ctx.model, _bn_batches(ctx, o))
    ev = predict(ctx.predictor, ctx.test, bs)
    te = scores(ev.y_true, ev.y_pred)
    shaped = {}  # the shape ratio on held-out samples: what a shape-loss run is chosen by
    if ctx.objective is not None:
        shaped["test_shape"] = shape.mean_ratio(
            ctx.objective, ctx.predictor, ctx.test, bs, ev.y_pred
        )
        if ctx.held_out is not None and len(ctx.held_out):
            shaped["targets_shape"] = shape.mean_ratio(
                ctx.objective, ctx.predictor, ctx.held_out, bs
            )
    t_eval = time.perf_counter() - t1
    elapsed = (history[-1]["elapsed_s"] if history else 0.0) + t_train + t_eval
    row = {
        "epoch": at,
        "train_loss": tr["mse"],
        "train_mae": tr["mae"],
        "train_r2": tr["r2"],
        "test_loss": te["mse"],
        "test_mae": te["mae"],
        "test_r2": te["r2"],
        **shaped,
        "lr": float(opt.param_groups[0]["lr"]),
        "train_s": t_train,
        "eval_s": t_eval,
        "elapsed_s": elapsed,
    }
    history.append(row)
    label = f"epoch {at:g}/{o.epochs}"
    extra = "".join(f"  {k} {v:.3f}" for k, v in shaped.items())
    info(
        f"{label}  train {tr['mse']:.4g}  test {te['mse']:.4g}  MAE {te['mae']:.4g}  "
        f"R2 {te['r2']:.4f}{extra}  ({t_train:.1f}+{t_eval:.1f} s, "
        f"{train_total / 60:.1f} min trained)"
    )
    sc = {"mse": te["mse"], "mae": te["mae"], "r2": te["r2"], "train_loss": tr["mse"], "epoch": at}
    sc.update(shaped)
    # best.pt: the best test R2, or with a shape loss the lowest held-out ratio (negated, so
    # that "higher is better" holds for the stored best either way)
    if shaped:
        key = -shaped.get("targets_shape", shaped["test_shape"])
    else:
        key = te["r2"]
    improved = key > state["best"]
    state["best"] = max(state["best"], key)
    payload = {
        **ctx.base,
        "state_dict": ctx.model.state_dict(),
        "scores": sc,
        "epoch": done_epochs if done_epochs is not None else int(at),
        "history": history,
        "best_r2": state["best"],
    }
    if improved:
        save_checkpoint(
            out / "best.pt", {**payload, "optimizer": None, "scheduler": None, "rng": None}
        )
    if done_epochs is not None:
        save_checkpoint(
            out / "last.pt",
            {
                **payload,
                "optimizer": opt.state_dict(),
                "scheduler": ctx.sched.state_dict(),
                "rng": rng_state(),
            },
        )
    runs.write_metrics(out / "metrics.csv", history)
    # once a row is scored the run folder is a result (best.pt, metrics.csv; with an epoch's
    # last.pt also a state for --resume): a stop signal (Ctrl-C, SLURM's SIGTERM) must keep it,
    # not remove it with the outputs a stopped command leaves behind. An epoch of a large set
    # can take an hour on a CPU, so the evaluations inside it (--eval-every) count too; the
    # plot of those rows stays with them.
    # The plot costs ~0.1 s: redraw it at most once a minute, and after the last epoch.
    if final or time.monotonic() - state["last_plot"] > 60:
        plots.learning_curve(
            history, out / "learning_curve.png", title=f"{o.model} ({out.name}, seed {ctx.seed})"
        )
        state["last_plot"] = time.monotonic()
    forget_committed()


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
