"""Broken trials in a batch: truncated reports and absurd numbers are named and skipped, never
stored, and a broken first file does not make the good ones look wrong."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.io.datasets.raw import RawDataset
from smnet_cli.io.fea.abaqus_rpt_writer import format_block

N = 120  # nodes per report


def _report(seed: int, footer: bool = True) -> bytes:
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(5), np.arange(6), np.arange(4), indexing="ij"), -1)
    rest = g.reshape(-1, 3)[:N] * 10.0
    u = rng.normal(scale=0.05, size=(N, 3))
    text = format_block([("PART-1-1", np.arange(1, N + 1), u, rest + u)], footer=footer)
    return text.encode()


@pytest.fixture
def lab(tmp_path):
    """Three good reports (U + COORD, with footers) and their commands."""
    for k in (1, 2, 3):
        (tmp_path / f"trial_{k}.rpt").write_bytes(_report(k))
    (tmp_path / "inputs.csv").write_text(
        "trial,a,b\ntrial_1,0.1,0.2\ntrial_2,0.3,0.4\ntrial_3,0.5,0.6\n"
    )
    return tmp_path


def _ingest(cli, d, *extra):
    files = [str(d / f"trial_{k}.rpt") for k in (1, 2, 3)]
    return cli(
        "ingest",
        "--abaqus",
        *files,
        "--controls",
        str(d / "inputs.csv"),
        "-o",
        str(d / "raw.h5"),
        *extra,
    )


def _row_end(data: bytes, k: int) -> int:
    """Offset of the newline ending the k-th data row of a report."""
    start = data.index(b"\n", data.index(b"-----", data.index(b"@Loc"))) + 1
    for _ in range(k):
        start = data.index(b"\n", start) + 1
    return data.index(b"\n", start)


@pytest.mark.parametrize("cut", [3000, 4111, 9001, ("row", 16), ("row", 60), ("row", 119)])
def test_a_truncated_first_report_is_named_and_skipped(cli, lab, cut):
    """`head -c CUT` of a good report, as the first of three: the error names it; --skip-bad
    leaves it out and keeps the two good ones. ("row", k): cut inside the last number of row k,
    so that the row still has all its columns (once accepted as a k-node trial)."""
    good = (lab / "trial_1.rpt").read_bytes()
    if isinstance(cut, tuple):
        cut = _row_end(good, cut[1]) - 3
    assert cut < len(good)
    (lab / "trial_1.rpt").write_bytes(good[:cut])
    code, _, err = _ingest(cli, lab)
    assert code == 1 and "trial_1.rpt" in err and "a truncated report" in err, err
    assert not (lab / "raw.h5").exists()
    code, _, err = _ingest(cli, lab, "--skip-bad")
    assert code == 0, err
    with RawDataset(lab / "raw.h5") as ds:
        assert ds.trial_ids == ["trial_2", "trial_3"] and ds.n_nodes == N


def test_a_report_cut_at_a_row_end_before_its_footer(cli, lab):
    """Whole rows, no footer where the others have one: still truncated (the node set may even be
    complete, the file is not)."""
    good = (lab / "trial_2.rpt").read_bytes()
    (lab / "trial_2.rpt").write_bytes(good[: good.index(b"Minimum")].rstrip() + b"\n")
    code, _, err = _ingest(cli, lab)
    assert code == 1 and "trial_2.rpt" in err and "footer" in err and "a truncated report" in err


def test_a_short_node_set_first_is_the_broken_one(cli, lab):
    """Reports without footers, the first cut at a row end: it has fewer nodes than its
    siblings, and it (not they) is named."""
    for k in (1, 2, 3):
        (lab / f"trial_{k}.rpt").write_bytes(_report(k, footer=False))
    lines = (lab / "trial_1.rpt").read_bytes().split(b"\n")
    (lab / "trial_1.rpt").write_bytes(b"\n".join(lines[: len(lines) - 40]) + b"\n")
    code, _, err = _ingest(cli, lab)
    assert code == 1 and "trial_1.rpt" in err and "a truncated report" in err, err
    assert err.startswith(f"Error: {lab / 'trial_1.rpt'}") and "37 missing" in err, err
    code, _, err = _ingest(cli, lab, "--skip-bad")
    assert code == 0, err
    with RawDataset(lab / "raw.h5") as ds:
        assert ds.trial_ids == ["trial_2", "trial_3"]


@pytest.mark.parametrize("value", ["1.E+300", "inf", "-1.E+31"])
def test_absurd_values_are_refused_at_the_reader(cli, lab, value):
    text = (lab / "trial_3.rpt").read_bytes().decode()
    lines = text.split("\n")
    k = next(i for i, ln in enumerate(lines) if ln.split()[:1] == ["7"])
    toks = lines[k].split()
    toks[2] = value
    lines[k] = "".join(t.rjust(16) for t in toks)
    (lab / "trial_3.rpt").write_text("\n".join(lines))
    code, _, err = _ingest(cli, lab)
    assert code == 1 and f"trial_3.rpt:{k + 1}" in err and "PART-1-1.7" in err, err
    assert "RuntimeWarning" not in err and not (lab / "raw.h5").exists()


def test_a_displacement_far_beyond_the_model_is_refused(cli, lab):
    text = (lab / "trial_3.rpt").read_bytes().decode()
    lines = text.split("\n")
    k = next(i for i, ln in enumerate(lines) if ln.split()[:1] == ["9"])
    toks = lines[k].split()
    toks[2] = "1.E+07"  # U1 of 10 km on a 50 m model: finite, still no deformation
    lines[k] = "".join(t.rjust(16) for t in toks)
    (lab / "trial_3.rpt").write_text("\n".join(lines))
    code, _, err = _ingest(cli, lab)
    assert code == 1 and "trial_3.rpt" in err and "times the model's size" in err, err


def test_a_single_report_cut_on_a_line_boundary_is_refused_for_a_known_device(cli, tmp_path):
    """One thermal report cut after 21 rows (and no footer to miss): alone, it has no other
    trial to differ from, but thermal's model has 3458 surface nodes."""
    from smnet_cli.solver.bases import load_forward

    rest = load_forward("thermal").rest[:21]
    text = format_block([("THERMAL", np.arange(1, 22), np.zeros((21, 3)), rest)], footer=False)
    (tmp_path / "trial_1.rpt").write_text(text)
    (tmp_path / "inputs.csv").write_text(",".join(["0"] * 152) + "\n")
    args = ["ingest", "--abaqus", str(tmp_path / "trial_1.rpt"), "--controls"]
    args += [str(tmp_path / "inputs.csv"), "--mech", "thermal", "-o", str(tmp_path / "raw.h5")]
    code, _, err = cli(*args)
    assert code == 1, err
    line = next(ln for ln in err.splitlines() if ln.startswith("Error:"))
    assert "trial_1.rpt" in line and "21 nodes" in line and "3458" in line, err
    assert not (tmp_path / "raw.h5").exists()
