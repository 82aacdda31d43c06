"""Render docs/img/readme_thermal.png: target scan, reproduction, per-point error (three panels).

    smnet invert examples/scans/thermal_example.ply --mech thermal --refine -o c.csv
    smnet reproduce c.csv --mech thermal -o reproduced.ply
    python docs/make_readme_figure.py examples/scans/thermal_example.ply reproduced.ply

Both clouds at full resolution in the device's frame (metres), so the third panel shows the shape
error rather than the spacing of two subsamples. Colours of the first two panels: distance from
the centre (the bulges); of the third: distance from each reproduced point to the target, in mm.
"""

from __future__ import annotations

import sys

from smnet_cli.io.scans import read_scan


def main(target: str, reproduced: str, out: str = "docs/img/readme_thermal.png") -> None:
    from smnet_cli.runtime.figure import target_figure

    labels = ("target scan", "device at the inverted commands")
    target_figure(
        read_scan(target),
        read_scan(reproduced),
        out,
        force=True,
        scale=1e3,
        unit="mm",
        labels=labels,
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main(*sys.argv[1:])
