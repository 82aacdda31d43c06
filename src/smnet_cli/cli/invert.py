"""`smnet invert`: 3D scans in, actuator commands out (onnxruntime + numpy; never imports torch)."""

from __future__ import annotations

import glob
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from smnet_cli.cli.common import Debug, Json, Quiet, command, emit_json
from smnet_cli.cli.options import takes
from smnet_cli.errors import InputError, UsageError
from smnet_cli.log import info, warn
from smnet_cli.options import argument, flag
from smnet_cli.options.invert import INPUT, LOOP, OUTPUT, RUNTIME, Options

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


@dataclass
class InvertArgs:
    """What `smnet invert` reads and writes, beside the inversion's own `Options`."""

    scans: list[str] | None = field(
        default=None,
        metadata=argument(
            help="Scans (PLY/OBJ/STL/OFF/GLB/XYZ/TXT/NPY/PCD), folders, globs, @list or -."
        ),
    )
    mech: str | None = field(
        default=None,
        metadata=flag(
            "--mech",
            help="The device whose shipped model runs (thermal, pneumatic, ionic3d, ionic2d).",
            panel=INPUT,
        ),
    )
    model: Path | None = field(
        default=None,
        metadata=flag("--model", help="An .onnx model from smnet export.", panel=INPUT),
    )
    list_file: Path | None = field(
        default=None,
        metadata=flag("--list", help="A file with one scan path per line.", panel=INPUT),
    )
    output: Path | None = field(
        default=None,
        metadata=flag("--output", "-o", help="CSV to write (default: stdout).", panel=OUTPUT),
    )
    wide: bool = field(
        default=False,
        metadata=flag(
            "--wide",
            help="One row per scan, a column per actuator (default: a row per actuator).",
            panel=OUTPUT,
        ),
    )
    threads: int = field(
        default=1,
        metadata=flag(
            "--threads", "-t", min=1, help="onnxruntime intra-op threads.", panel=RUNTIME
        ),
    )


@command
@takes(InvertArgs, Options, panels=(INPUT, LOOP, OUTPUT, RUNTIME))
def invert(
    args: InvertArgs,
    opts: Options,
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Turn 3D scans of a target shape into the actuator commands that make the device take it.

    Each scan is prepared like the training data, checked, answered by the network and refined
    through the device's forward model; the CSV goes to stdout or -o (docs/invert.md).

    Example: smnet invert scans/*.ply --mech thermal -o commands.csv --json
    """
    from smnet_cli.atomic import atomic_open, check_output
    from smnet_cli.io.commands.writer import CommandWriter
    from smnet_cli.runtime import load_model
    from smnet_cli.runtime.invert import (
        check_outputs,
        invert_scans,
        staged_outputs,
        writer_columns,
    )

    output = args.output
    if json_ and output is None:
        raise UsageError("--json prints the summary on stdout: pass -o FILE.csv for the commands")
    sources = expand_sources(args.scans or [], args.list_file, opts.skip_bad)
    if output is not None:  # a folder of scans may hold the CSV of an earlier run
        sources = [s for s in sources if s == "-" or Path(s).resolve() != output.resolve()]
    if not sources:
        raise UsageError("no scans given", hint="smnet invert SCAN... --mech NAME (or --list FILE)")
    if "-" in sources or opts.fmt:  # a missing or unknown --format fails before the model loads
        from smnet_cli.io.scans import detect_format

        detect_format("-" if "-" in sources else sources[0], opts.fmt)
    if output is not None:
        check_output(output, opts.force)
    check_outputs(opts, sources)
    t0 = time.perf_counter()
    pred = load_model(model=args.model, mech=args.mech, threads=args.threads)
    meta = pred.meta
    info(
        f"{pred.path.name}: {meta.model_name} for {meta.device_name} "
        f"({meta.n_actuators} actuators, {meta.preprocess.get('points')} points per scan)"
    )

    def run(f):
        writer = CommandWriter(f, meta.device_spec, wide=args.wide, extra=writer_columns(opts))
        with staged_outputs(opts, sources) as staged:  # --reproduce, --plot: all files or none
            results = invert_scans(pred, sources, writer, staged)
            if all("skipped" in r for r in results):  # raised inside atomic_open: no file is left
                raise InputError(
                    f"none of the {len(results)} scans could be inverted",
                    hint="see the warnings above",
                )
        return results

    if output is None:
        results = run(sys.stdout)
        sys.stdout.flush()
    else:
        with atomic_open(output, "w", force=opts.force, newline="") as f:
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
    for path in _written(results, opts):
        info(f"wrote {path}")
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
                "format": "wide" if args.wide else "long",
                "seed": opts.seed,
                "threads": args.threads,
                "batch_size": opts.batch_size,
                "total_s": round(total, 4),
                "n_scans": len(results),
                "n_skipped": len(results) - len(done),
                "scans": results,
            }
        )


def _written(results: list[dict], opts: Options) -> list[str]:
    """The --reproduce and --plot files of a run, in the scans' order (said once they exist)."""
    out = []
    for r in results:
        rep = r.get("reproduce") or {}
        out += [rep[k] for k in ("scan_ply", "reproduced_ply") if k in rep]
        if "plot" in r:
            out.append(r["plot"])
    if opts.reproduce is not None and any("reproduce" in r for r in results):
        out.append(str(opts.reproduce / "reproduce.csv"))
    return out
