"""`smnet fit-forward`: a forward surrogate (commands -> surface) from a raw FEA dataset."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from smnet_cli.cli.common import Debug, Force, Json, Quiet, RawInput, Seed, command, emit_json
from smnet_cli.log import info


@command
def fit_forward(
    raw: RawInput,
    output: Annotated[Path, typer.Option("--output", "-o", help="Forward model to write (.npz).")],
    method: Annotated[
        str,
        typer.Option("--method", help="linear (X = X0 + B c) or quadratic (adds c_a c_b terms)."),
    ] = "linear",
    test: Annotated[
        float, typer.Option("--test", help="Held-out trials: a fraction (<1) or a count.")
    ] = 0.1,
    neighbours: Annotated[
        int, typer.Option("--neighbours", help="quadratic: pair terms per actuator (nearest ones).")
    ] = 6,
    ridge: Annotated[float, typer.Option("--ridge", help="Relative ridge penalty.")] = 1e-6,
    seed: Seed = 0,
    force: Force = False,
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

    check_output(output, force)
    model, report = fit(
        raw, method=method, test=test, seed=seed, neighbours=neighbours, ridge=ridge
    )
    with atomic_path(output, force) as tmp:
        model.save(tmp)
    summary = {"output": str(output), **report.to_dict()}
    info(
        f"{method} surrogate: held-out R2 {report.r2:.5f}, node error mean {report.node_error_mean:.3g} m, "
        f"p95 {report.node_error_p95:.3g} m, max {report.node_error_max:.3g} m "
        f"({report.train_trials} train / {report.test_trials} test trials) -> {output}"
    )
    if report.linear_r2 is not None:
        info(f"linear fit on the same held-out trials: R2 {report.linear_r2:.5f}")
    if json_:
        emit_json(summary)
