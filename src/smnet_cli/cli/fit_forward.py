"""`smnet fit-forward`: a forward surrogate (commands -> surface) from a raw FEA dataset."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from smnet_cli.cli.common import Debug, Force, Json, Quiet, command, emit_json
from smnet_cli.cli.options import takes
from smnet_cli.log import info
from smnet_cli.options import argument, flag
from smnet_cli.options.fit_forward import FitForwardOptions


@dataclass
class FitForwardArgs:
    """What `smnet fit-forward` reads and writes, beside the library's `FitForwardOptions`."""

    raw: Path = field(metadata=argument(help="Raw dataset (from smnet ingest or simulate)."))
    output: Path = field(metadata=flag("--output", "-o", help="Forward model to write (.npz)."))


@command
@takes(FitForwardArgs, FitForwardOptions)
def fit_forward(
    args: FitForwardArgs,
    opts: FitForwardOptions,
    force: Force = False,  # the command writes the model, not the library
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Fit a forward surrogate from a lab's own FEA trials and say how linear the device is.

    The linear surrogate is a response basis like the shipped ones; `--method quadratic` adds
    second-order terms for each actuator and its nearest neighbours. The held-out R2 of the
    displacements and the per-node error answer "how linear is my device?".

    Example: smnet fit-forward raw.h5 -o forward.npz --method quadratic
    """
    from smnet_cli.atomic import atomic_path, check_output
    from smnet_cli.solver.surrogate import fit_forward as fit

    output = args.output
    check_output(output, force)
    model, report = fit(args.raw, opts)
    with atomic_path(output, force) as tmp:
        model.save(tmp)
    summary = {"output": str(output), **report.to_dict()}
    info(
        f"{opts.method} surrogate: held-out R2 {report.r2:.5f}, node error mean "
        f"{report.node_error_mean:.3g} m, p95 {report.node_error_p95:.3g} m, max "
        f"{report.node_error_max:.3g} m ({report.train_trials} train / {report.test_trials} test "
        f"trials) -> {output}"
    )
    if report.linear_r2 is not None:
        info(f"linear fit on the same held-out trials: R2 {report.linear_r2:.5f}")
    if json_:
        emit_json(summary)
