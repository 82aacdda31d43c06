"""`smnet invert`: 3D scans in, actuator commands out (onnxruntime + numpy; never imports torch)."""

from __future__ import annotations

import glob
import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from smnet_cli.cli.aliases import renamed
from smnet_cli.cli.common import Debug, Force, Json, Quiet, Seed, command, emit_json
from smnet_cli.errors import InputError, UsageError
from smnet_cli.log import info, warn

_GLOB = set("*?[")


def expand_sources(
    scans: list[str], list_file: Path | None = None, skip_bad: bool = False
) -> list[str]:
    """Scan arguments -> paths: files, folders (their scan files), globs, @lists, and `-`.

    A path that is no readable scan file stops here, unless `skip_bad`: then it is kept, so that
    the reader skips it with the others and the summary lists it.
    """
    from smnet_cli.io.scans import EXTENSIONS, check_scan_path

    args = list(scans)
    if list_file is not None:
        args.append(f"@{list_file}")
    out: list[str] = []
    for a in args:
        if a == "-":
            out.append(a)
        elif a.startswith("@"):
            p = Path(a[1:])
            if not p.is_file():
                raise InputError("no such list file", p, hint="one scan path per line")
            lines = [ln.strip() for ln in p.read_text().splitlines()]
            out += expand_sources(
                [ln for ln in lines if ln and not ln.startswith("#")], skip_bad=skip_bad
            )
        elif Path(a).is_dir():
            found = sorted(
                str(f)
                for f in Path(a).iterdir()
                # .csv in a folder is far more often a commands table (invert's own output, a
                # truth table) than an XYZ scan: name such a scan explicitly to invert it
                if f.is_file() and f.suffix.lower() in EXTENSIONS and f.suffix.lower() != ".csv"
            )
            if not found:
                raise InputError(
                    "folder has no scan files",
                    a,
                    hint=f"scan extensions: {', '.join(sorted(EXTENSIONS))}",
                )
            out += found
        elif _GLOB & set(a) and not Path(a).exists():
            found = sorted(glob.glob(a))
            if not found:
                raise InputError("no file matches this pattern", a)
            out += found
        elif not Path(a).is_file() and not skip_bad:
            check_scan_path(Path(a))
        else:
            out.append(a)
    if out.count("-") > 1:
        raise UsageError("stdin (-) can be read only once")
    return out


@command
def invert(
    scans: Annotated[
        list[str] | None,
        typer.Argument(
            help="Scans (PLY/OBJ/STL/OFF/GLB/XYZ/TXT/NPY/PCD), folders, globs, "
            "@list.txt, or - for stdin (with --format)."
        ),
    ] = None,
    mech: Annotated[
        str | None,
        typer.Option(
            "--mech",
            help="The device, whose shipped model runs: thermal, pneumatic, ionic3d, ionic2d.",
        ),
    ] = None,
    model: Annotated[
        Path | None, typer.Option("--model", help="An .onnx model from smnet export.")
    ] = None,
    model_old: Annotated[Path | None, typer.Option("-m", hidden=True)] = None,
    output: Annotated[
        Path | None, typer.Option("--output", "-o", help="CSV to write (default: stdout).")
    ] = None,
    wide: Annotated[
        bool,
        typer.Option(
            "--wide",
            help="One row per scan, one column per actuator name "
            "(default: long, one row per scan and actuator).",
        ),
    ] = False,
    list_file: Annotated[
        Path | None, typer.Option("--list", help="A file with one scan path per line.")
    ] = None,
    fmt: Annotated[
        str | None, typer.Option("--format", help="Force the scan format (needed for -).")
    ] = None,
    align: Annotated[
        bool,
        typer.Option(
            "--align",
            help="Rigidly align each scan to the device's rest shape (ICP, at most 15 degrees).",
        ),
    ] = False,
    remove_outliers: Annotated[
        bool,
        typer.Option(
            "--remove-outliers", help="Drop statistical outliers (stray scanner points) first."
        ),
    ] = False,
    keep_strays: Annotated[
        bool,
        typer.Option(
            "--keep-strays",
            help="Keep the far strays (isolated points farther out than any point that is not) "
            "that are dropped by default: they alone would set the scan's scale.",
        ),
    ] = False,
    reproduce: Annotated[
        Path | None,
        typer.Option(
            "--reproduce",
            help="Folder: write the prepared scan and the shape the device will take (PLY, via "
            "its forward model, both in the model's normalised frame, not metres: compare them "
            "with each other; smnet reproduce writes metres) and Chamfer/Hausdorff/complexity "
            "(reproduce.csv).",
        ),
    ] = None,
    forward: Annotated[
        str | None,
        typer.Option(
            "--forward",
            help="Forward model for --reproduce, --refine and --method optimize: a .npz from "
            "smnet fit-forward or a device name (default: the model's device).",
        ),
    ] = None,
    refine: Annotated[
        bool | None,
        typer.Option(
            "--refine/--no-refine",
            help="Closed loop: refine the network's commands through the forward model until "
            "the Chamfer distance to the scan stops falling (default: wherever the device has a "
            "forward model; --no-refine: the network's answer alone, in milliseconds).",
            show_default=False,
        ),
    ] = None,
    method: Annotated[
        str,
        typer.Option(
            "--method",
            help="network (the model's answer) or optimize (the closed "
            "loop from zero commands, no network: the baseline for the network).",
        ),
    ] = "network",
    plot: Annotated[
        Path | None,
        typer.Option(
            "--plot",
            help="Folder: a PNG per scan of the target, the device's shape at the commands and "
            "the distance between them (made if missing).",
        ),
    ] = None,
    starts: Annotated[
        str,
        typer.Option(
            "--starts",
            help="Where the refining closed loop starts, comma-separated (network, zero); "
            "the closest result is kept ('network' alone is about twice as fast).",
        ),
    ] = "network,zero",
    against: Annotated[
        str,
        typer.Option(
            "--against",
            help="What the closed loop (refine, --method optimize) matches: scan (its "
            "own points, centred and scaled to a largest norm of 1; strays near the scan count, "
            "so --remove-outliers if it has many) or prepared (the model's voxel-averaged cloud "
            "of N points).",
        ),
    ] = "scan",
    pose: Annotated[
        str,
        typer.Option(
            "--pose",
            help="What of the scan's pose the closed loop fits with the commands: frame (none: "
            "its centroid and largest norm place it), shift-scale, or similarity (a small turn "
            "too), robust to a scanner's noise, missing face and uneven density.",
        ),
    ] = "frame",
    trim: Annotated[
        float | None,
        typer.Option(
            "--trim",
            min=0.0,
            help="With --pose shift-scale or similarity: pairs of points further apart than "
            "this (the scan's unit frame, largest norm 1) are cut from the closed loop's "
            "distance, so a face the scanner missed or a stray point pulls nothing.",
        ),
    ] = None,
    orient: Annotated[
        str,
        typer.Option(
            "--orient",
            help="given (the scan's axes are the device's) or auto: try the device's symmetries "
            "(a cube's 24 rotations, a plate's 8) and keep the closest; the choice is in --json "
            "and a '#' line of the CSV.",
        ),
    ] = "given",
    batch_size: Annotated[
        int, typer.Option("--batch-size", "-b", min=1, help="Scans per model call.")
    ] = 32,
    threads: Annotated[
        int, typer.Option("--threads", "-t", min=1, help="onnxruntime intra-op threads.")
    ] = 1,
    skip_bad: Annotated[
        bool,
        typer.Option(
            "--skip-bad",
            help="Warn about and skip missing, unreadable or implausible scans instead of "
            "stopping (they are listed at the end and in --json); exit 1 only if none is left.",
        ),
    ] = False,
    seed: Seed = 0,
    force: Force = False,
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Turn 3D scans of a target shape into the actuator commands that make the device take it.

    Each scan is prepared exactly like the model's training data (the preprocessing record in the
    model), checked against the device (point count, extent, a flat scan of a cube device), run
    through the model in batches, and clipped to the command range. The CSV is long
    (scan, actuator, name, face, row, col, value) or, with --wide, one row per scan with a column
    per actuator name. Progress and warnings go to stderr; with --json a summary per scan (points
    used, time, clipped commands) goes to stdout, so the CSV then needs -o.

    --orient auto is for a target with no marked faces (a clay model): each of the device's
    symmetries is tried and the one whose answer the forward model brings closest is kept.

    Each answer is then checked and improved through the device's forward model (or a surrogate
    from smnet fit-forward, --forward): nearest-neighbour matches with the scan alternate with
    bounded least-squares steps until the Chamfer distance stops falling, from the network's
    answer and from zero commands, the closer kept; --json reports it before and after. On shapes
    no training saw this comes 1.1-3x closer than the network alone; --no-refine skips it (a
    device with no forward model is not refined). --method optimize runs the loop from zero
    commands without the network.
    Both match the scan's own points, centred and scaled to a largest norm of 1: the cloud a user
    compares the result with (--against prepared: the model's prepared cloud).

    Example:

        smnet invert scans/*.ply --mech thermal -o commands.csv --align --json
    """
    from smnet_cli.atomic import atomic_open, check_output
    from smnet_cli.io.commands.writer import CommandWriter
    from smnet_cli.runtime import load_model
    from smnet_cli.runtime.invert import Options, check_outputs, invert_scans

    model = renamed(model_old, "-m", model, "--model")  # -m names a model to train (train)
    if json_ and output is None:
        raise UsageError("--json prints the summary on stdout: pass -o FILE.csv for the commands")
    sources = expand_sources(scans or [], list_file, skip_bad)
    if output is not None:  # a folder of scans may hold the CSV of an earlier run
        sources = [s for s in sources if s == "-" or Path(s).resolve() != output.resolve()]
    if not sources:
        raise UsageError("no scans given", hint="smnet invert SCAN... --mech NAME (or --list FILE)")
    if method not in ("network", "optimize"):
        raise UsageError(f"--method {method!r}: use network or optimize")
    if forward is not None and reproduce is None and refine is False and method == "network":
        raise UsageError(
            "--forward only applies with --reproduce DIR, refining (not --no-refine) or "
            "--method optimize"
        )
    start_list = tuple(x.strip() for x in starts.split(",") if x.strip())
    if not start_list or not set(start_list) <= {"network", "zero"}:
        raise UsageError(f"--starts {starts!r}: a comma-separated list of network and zero")
    if orient not in ("given", "auto"):
        raise UsageError(f"--orient {orient!r}: use given or auto")
    if against not in ("scan", "prepared"):
        raise UsageError(f"--against {against!r}: use scan or prepared")
    if pose not in ("frame", "rigid", "shift-scale", "similarity"):
        raise UsageError(f"--pose {pose!r}: use frame, rigid, shift-scale or similarity")
    if pose != "frame" and refine is False and method == "network":
        raise UsageError(f"--pose {pose} fits the closed loop's pose: drop --no-refine")
    if trim is not None and pose == "frame":
        raise UsageError("--trim needs --pose rigid, shift-scale or similarity")
    if trim is not None and trim <= 0:
        raise UsageError(f"--trim {trim}: a distance > 0 (the scan's unit frame, e.g. 0.05)")
    if output is not None:
        check_output(output, force)
    opts = Options(
        fmt=fmt,
        align=align,
        remove_outliers=remove_outliers,
        keep_strays=keep_strays,
        seed=seed,
        batch_size=batch_size,
        skip_bad=skip_bad,
        reproduce=reproduce,
        forward=forward,
        force=force,
        method=method,
        refine=refine,
        starts=start_list,
        orient=orient,
        against=against,
        pose=pose,
        trim=trim,
        plot=plot,
    )
    check_outputs(opts, sources)
    t0 = time.perf_counter()
    pred = load_model(model=model, mech=mech, threads=threads)
    meta = pred.meta
    info(
        f"{pred.path.name}: {meta.model_name} for {meta.device_name} "
        f"({meta.n_actuators} actuators, {meta.preprocess.get('points')} points per scan)"
    )

    def run(f):
        writer = CommandWriter(f, meta.device_spec, wide=wide)
        results = invert_scans(pred, sources, writer, opts)
        if all("skipped" in r for r in results):  # raised inside atomic_open: no file is left
            raise InputError(
                f"none of the {len(results)} scans could be inverted", hint="see the warnings above"
            )
        return results

    if output is None:
        results = run(sys.stdout)
        sys.stdout.flush()
    else:
        with atomic_open(output, "w", force=force, newline="") as f:
            results = run(f)
    total = time.perf_counter() - t0
    done = [r for r in results if "skipped" not in r]
    clipped = sum(r["clipped"] for r in done)
    if clipped:
        warn(f"{clipped} commands were outside {list(meta.command_range)} and were clipped")
    info(
        f"inverted {len(done)} scan(s) in {total:.2f} s ({total / len(done):.3f} s per scan)"
        + (f"; wrote {output}" if output else "")
    )
    skipped = [r["scan"] for r in results if "skipped" in r]
    if skipped:
        warn(f"skipped {len(skipped)} of {len(results)} scans: {', '.join(skipped)}")
    if json_:
        emit_json(
            {
                "model": str(pred.path),
                "model_name": meta.model_name,
                "device": meta.device_name,
                "output": str(output),
                "format": "wide" if wide else "long",
                "seed": seed,
                "threads": threads,
                "batch_size": batch_size,
                "total_s": round(total, 4),
                "n_scans": len(results),
                "n_skipped": len(results) - len(done),
                "scans": results,
            }
        )
