"""`smnet ingest` end to end, in-process: round trips through HDF5 and every error path."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from smnet_cli.io.datasets.raw import RawDataset
from smnet_cli.io.fea.abaqus_rpt_writer import format_block

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture
def batch(tmp_path, fixtures):
    """A folder with the three fixture trials and their commands, like a lab's `out/`."""
    src = fixtures / "ingest"
    out = tmp_path / "out"
    out.mkdir()
    for k in (1, 2, 3):
        shutil.copy(src / f"trial_{k:03d}.rpt", out)
    shutil.copy(src / "inputs_order.csv", tmp_path / "inputs.csv")
    shutil.copy(src / "inputs_ids.csv", tmp_path / "inputs_ids.csv")
    shutil.copy(src / "model.inp", tmp_path / "model.inp")
    return tmp_path


def _files(d):
    return sorted(str(p) for p in (d / "out").glob("*.rpt"))


def _nothing_written(d):
    return not list(d.glob("*.h5")) and not list(d.glob(".*.tmp")) and not list(d.glob(".smnet*"))


def test_brief_form(cli, batch, monkeypatch):
    """`smnet ingest --abaqus out/*.rpt --controls inputs.csv -o raw.h5` exactly as a user types it."""
    monkeypatch.chdir(batch)
    files = sorted(f"out/{p.name}" for p in (batch / "out").glob("*.rpt"))  # the shell's glob
    code, out, err = cli("ingest", "--abaqus", *files, "--controls", "inputs.csv", "-o", "raw.h5")
    assert code == 0, err
    assert out == ""  # stdout is for data only
    assert "3 trials x 32 nodes" in err and "Increment 20" in err
    with RawDataset(batch / "raw.h5") as ds:
        assert ds.n_trials == 3 and ds.n_nodes == 32
        assert ds.trial_ids == ["trial_001", "trial_002", "trial_003"]
        np.testing.assert_allclose(ds.commands, np.loadtxt(batch / "inputs.csv", delimiter=","))
        assert sorted(set(ds.node_instance)) == ["BASE-1", "FINGER-1"]
        assert ds.meta.device == "custom" and ds.meta.n_actuators == 2
        assert {p for p, _ in ds.meta.sources} >= {"inputs.csv", "out/trial_001.rpt"}
        assert all(len(s) == 64 for _, s in ds.meta.sources)


def test_round_trip_values(cli, batch, fixtures):
    """Displacements and rest positions in the dataset equal what the reports say (m)."""
    from smnet_cli.io.fea import abaqus_rpt

    out = batch / "raw.h5"
    code, _, err = cli(
        "ingest", *_files(batch), "--controls", batch / "inputs.csv", "-o", out, "-u", "mm"
    )
    assert code == 0, err
    nd = abaqus_rpt.read(batch / "out" / "trial_002.rpt")
    with RawDataset(out) as ds:
        assert ds.meta.length_unit == "m"
        i = ds.trial_ids.index("trial_002")
        np.testing.assert_allclose(ds.displacement(i), nd.u * 1e-3, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(ds.rest, (nd.coord - nd.u) * 1e-3, atol=1e-7)  # 6 digits
        np.testing.assert_allclose(ds.positions(i), nd.coord * 1e-3, atol=1e-7)


def test_json_summary(cli, batch):
    code, out, _ = cli(
        "ingest",
        "--abaqus",
        *_files(batch),
        "--controls",
        batch / "inputs.csv",
        "-o",
        batch / "raw.h5",
        "--json",
        "-q",
    )
    s = json.loads(out)
    assert code == 0 and s["trials"] == 3 and s["nodes"] == 32
    assert s["instances"] == ["FINGER-1", "BASE-1"] and s["skipped"] == []
    assert "Increment 20" in s["frame"] and "COORD - U" in s["rest"]
    assert "m (assumed)" in s["length_unit"]


def test_frame_selection_and_rest_frame0(cli, batch):
    out = batch / "f0.h5"
    code, out_json, err = cli(
        "ingest",
        *_files(batch),
        "--controls",
        batch / "inputs.csv",
        "-o",
        out,
        "--abaqus-frame",
        "0",
        "--json",
    )
    assert code == 0, err
    s = json.loads(out_json)
    assert "Increment 0" in s["frame"]
    with RawDataset(out) as ds:
        assert np.abs(ds.displacement(slice(None))).max() == 0
    code, out_json, err = cli(
        "ingest",
        *_files(batch),
        "--controls",
        batch / "inputs.csv",
        "-o",
        batch / "r0.h5",
        "--rest",
        "frame0",
        "--json",
    )
    assert code == 0, err
    assert "frame 0" in json.loads(out_json)["rest"]


def test_rest_from_inp_and_u_only(cli, batch, fixtures):
    """A 6.x two-line report with U only gets its rest positions from the .inp."""
    rpt = batch / "out2"
    rpt.mkdir()
    shutil.copy(fixtures / "ingest" / "abaqus_6x_two_line_u_only.rpt", rpt / "trial_1.rpt")
    (batch / "one.csv").write_text("0.5,-0.2\n")
    code, _, err = cli(
        "ingest", rpt / "trial_1.rpt", "--controls", batch / "one.csv", "-o", batch / "a.h5"
    )
    assert code == 1 and "U without COORD" in err and "--rest" in err
    code, out, err = cli(
        "ingest",
        rpt / "trial_1.rpt",
        "--controls",
        batch / "one.csv",
        "-o",
        batch / "a.h5",
        "--rest",
        batch / "model.inp",
        "--step",
        "Step-1",
        "--json",
    )
    assert code == 0, err
    s = json.loads(out)
    assert "Step-1" in s["frame"] and "Increment 10" in s["frame"]
    with RawDataset(batch / "a.h5") as ds:
        from smnet_cli.io.fea import abaqus_inp

        np.testing.assert_allclose(ds.rest, abaqus_inp.read(batch / "model.inp").rest)


def test_match_by_id_column(cli, batch):
    code, out, err = cli(
        "ingest",
        *_files(batch),
        "--controls",
        batch / "inputs_ids.csv",
        "-o",
        batch / "raw.h5",
        "--json",
    )
    assert code == 0, err
    assert "id column" in json.loads(out)["matched"]
    with RawDataset(batch / "raw.h5") as ds:
        np.testing.assert_allclose(ds.commands, np.loadtxt(batch / "inputs.csv", delimiter=","))


def test_match_by_pattern(cli, batch):
    code, out, err = cli(
        "ingest",
        *_files(batch),
        "--controls",
        batch / "inputs.csv",
        "-o",
        batch / "raw.h5",
        "--match",
        r"trial_(\d+)",
        "--json",
    )
    assert code == 0, err
    assert "1-based" in json.loads(out)["matched"]


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_jobs_give_the_same_dataset(cli, batch, jobs):
    out = batch / f"j{jobs}.h5"
    code, _, err = cli(
        "ingest", *_files(batch), "--controls", batch / "inputs.csv", "-o", out, "-j", jobs
    )
    assert code == 0, err
    with RawDataset(out) as ds:
        d = ds.displacement(slice(None))
    code, _, _ = cli(
        "ingest", *_files(batch), "--controls", batch / "inputs.csv", "-o", batch / "ref.h5"
    )
    with RawDataset(batch / "ref.h5") as ds:
        np.testing.assert_array_equal(ds.displacement(slice(None)), d)


def test_shards_merge_back(cli, batch):
    parts = []
    for k in (1, 2):
        p = batch / f"part{k}.h5"
        code, _, err = cli(
            "ingest",
            *_files(batch),
            "--controls",
            batch / "inputs.csv",
            "-o",
            p,
            "--shard",
            f"{k}/2",
        )
        assert code == 0, err
        parts.append(p)
    code, _, err = cli("ingest", "--merge", parts[1], parts[0], "-o", batch / "all.h5")
    assert code == 0, err
    with RawDataset(batch / "all.h5") as ds, RawDataset(parts[0]) as p1:
        assert ds.trial_ids == ["trial_001", "trial_002", "trial_003"]
        assert p1.n_trials == 1
        assert "shard" not in ds.meta.extra


def test_device_checks_width_and_range(cli, batch):
    code, _, err = cli(
        "ingest",
        *_files(batch),
        "--controls",
        batch / "inputs.csv",
        "-o",
        batch / "raw.h5",
        "--mech",
        "thermal",
    )
    assert code == 1 and "152 actuators" in err and _nothing_written(batch)
    (batch / "wide.csv").write_text("0.5,-0.2\n0.3,1.5\n0.1,0.1\n")
    code, _, err = cli(
        "ingest",
        *_files(batch),
        "--controls",
        batch / "wide.csv",
        "-o",
        batch / "raw.h5",
        "--actuators",
        "2",
    )
    assert code == 0  # no device: the observed range is recorded, nothing to check against
    dev = batch / "dev.json"
    dev.write_text(
        json.dumps(
            {
                "name": "pair",
                "command_range": [-1, 1],
                "actuators": [
                    {"index": i, "name": f"a{i}", "centre": [i, 0, 0], "normal": [0, 0, 1]}
                    for i in range(2)
                ],
            }
        )
    )
    code, _, err = cli(
        "ingest",
        *_files(batch),
        "--controls",
        batch / "wide.csv",
        "-o",
        batch / "d.h5",
        "--mech",
        dev,
    )
    assert code == 1 and "wide.csv:2" in err and "outside the range [-1, 1]" in err


def _corrupt(batch, name, fn):
    p = batch / "out" / name
    p.write_bytes(fn(p.read_bytes()))


@pytest.mark.parametrize(
    "name,corruption,message",
    [
        ("truncated", lambda b: b[: len(b) * 2 // 3 - 37], "truncated"),
        ("empty", lambda b: b"", "empty"),
        ("binary", lambda b: bytes(range(256)) * 20, "binary"),
        ("nan", lambda b: _edit_row(b, 17, lambda t: t[:2] + [b"NaN"] + t[3:]), "NaN"),
        ("wrong column count", lambda b: _edit_row(b, 17, lambda t: t[:-1]), "expected 8 values"),
        ("garbage", lambda b: _edit_row(b, 5, lambda t: t[:3] + [b"1.0x3"] + t[4:]), "'1.0x3'"),
        ("missing node", lambda b: _drop_row(b, 17), "missing (FINGER-1.17)"),
    ],
)
def test_bad_trial_is_named_and_nothing_written(cli, batch, name, corruption, message):
    _corrupt(batch, "trial_002.rpt", corruption)
    code, out, err = cli(
        "ingest", *_files(batch), "--controls", batch / "inputs.csv", "-o", batch / "raw.h5"
    )
    assert code == 1, err
    assert "trial_002.rpt" in err and message in err
    assert _nothing_written(batch)


def _last_row(lines: list[bytes], label: int) -> int:
    """Index of the FINGER-1 row `label` in the last frame (the one ingested)."""
    return max(
        i
        for i, ln in enumerate(lines)
        if ln.split()[:1] == [str(label).encode()]
        and len(ln.split()) == 8
        and i > len(lines) // 2
        and i < len(lines) * 0.8
    )


def _drop_row(b: bytes, label: int) -> bytes:
    lines = b.split(b"\r\n")
    k = _last_row(lines, label)
    return b"\r\n".join(lines[:k] + lines[k + 1 :])


def _edit_row(b: bytes, label: int, fn) -> bytes:
    lines = b.split(b"\r\n")
    k = _last_row(lines, label)
    lines[k] = b"".join(t.rjust(16) for t in fn(lines[k].split()))
    return b"\r\n".join(lines)


def test_skip_bad_lists_the_trial(cli, batch):
    _corrupt(batch, "trial_002.rpt", lambda b: _drop_row(b, 17))
    code, out, err = cli(
        "ingest",
        *_files(batch),
        "--controls",
        batch / "inputs.csv",
        "-o",
        batch / "raw.h5",
        "--skip-bad",
        "--json",
    )
    assert code == 0, err
    s = json.loads(out)
    assert s["trials"] == 2 and s["skipped"][0]["trial"] == "trial_002"
    assert "FINGER-1.17" in s["skipped"][0]["reason"] and "skipped trial_002" in err
    with RawDataset(batch / "raw.h5") as ds:
        assert ds.trial_ids == ["trial_001", "trial_003"]
        np.testing.assert_allclose(ds.commands[1], [0.9, 0.1])


def test_mismatched_node_sets_across_trials(cli, batch, fixtures):
    """A trial whose mesh differs (an extra instance) is an error naming the extra nodes."""
    p = batch / "out" / "trial_003.rpt"
    extra = format_block(
        [("TOOL-1", np.array([1, 2]), np.zeros((2, 3)), np.ones((2, 3)))],
        step="Inflate",
        frame="Increment     20: Step Time =    1.000",
    )
    p.write_bytes(p.read_bytes() + extra.replace("\n", "\r\n").encode())
    code, _, err = cli(
        "ingest", *_files(batch), "--controls", batch / "inputs.csv", "-o", batch / "raw.h5"
    )
    assert code == 1 and "trial_003.rpt" in err and "2 extra (TOOL-1.1, TOOL-1.2)" in err
    assert _nothing_written(batch)


def test_more_commands_than_trials(cli, batch):
    (batch / "more.csv").write_text("0.5,-0.2\n-0.3,0.8\n0.9,0.1\n0.2,0.2\n")
    code, _, err = cli(
        "ingest", *_files(batch), "--controls", batch / "more.csv", "-o", batch / "raw.h5"
    )
    assert code == 1 and "4 command rows for 3 trial files" in err and _nothing_written(batch)


def test_existing_output_is_not_clobbered(cli, batch):
    out = batch / "raw.h5"
    out.write_bytes(b"precious")
    code, _, err = cli("ingest", *_files(batch), "--controls", batch / "inputs.csv", "-o", out)
    assert code == 2 and "exists" in err and out.read_bytes() == b"precious"
    _corrupt(batch, "trial_003.rpt", lambda b: b[:500])
    code, _, err = cli(
        "ingest", *_files(batch), "--controls", batch / "inputs.csv", "-o", out, "--force"
    )
    assert code == 1 and out.read_bytes() == b"precious"  # a failed run leaves the old file
    assert not list(batch.glob(".*"))


def test_usage_errors(cli, batch):
    code, _, err = cli("ingest", "--controls", batch / "inputs.csv", "-o", batch / "raw.h5")
    assert code == 2 and "give trial files" in err
    code, _, err = cli("ingest", *_files(batch), "-o", batch / "raw.h5")
    assert code == 2 and "--controls" in err
    code, _, err = cli(
        "ingest",
        *_files(batch),
        "--controls",
        batch / "inputs.csv",
        "-o",
        batch / "raw.h5",
        "--shard",
        "3/2",
    )
    assert code == 2 and "--shard" in err
    code, _, err = cli(
        "ingest",
        *_files(batch),
        "--controls",
        batch / "inputs.csv",
        "-o",
        batch / "raw.h5",
        "--rest",
        "nowhere.inp",
    )
    assert code == 2 and "nowhere.inp" in err
    code, _, err = cli(
        "ingest",
        *_files(batch),
        "--controls",
        batch / "inputs.csv",
        "-o",
        batch / "raw.h5",
        "--format",
        "ansys",
    )
    assert code == 2 and "unknown format" in err
    code, _, err = cli(
        "ingest",
        *_files(batch),
        "--controls",
        batch / "inputs.csv",
        "-o",
        batch / "raw.h5",
        "--step",
        "Deflate",
    )
    assert code == 1 and "no step 'Deflate'" in err and "'Inflate'" in err
    assert _nothing_written(batch)


def test_comsol_through_the_cli(cli, tmp_path, fixtures):
    src = fixtures / "ingest"
    for k in (1, 2):
        shutil.copy(src / "comsol_6x_spreadsheet_mm_m.txt", tmp_path / f"run{k}.txt")
    (tmp_path / "c.csv").write_text("trial,a\nrun2,0.5\nrun1,1\n")
    code, out, err = cli(
        "ingest",
        "--comsol",
        tmp_path / "run1.txt",
        tmp_path / "run2.txt",
        "--controls",
        tmp_path / "c.csv",
        "-o",
        tmp_path / "c.h5",
        "--solution",
        "0.5",
        "--json",
    )
    assert code == 0, err
    s = json.loads(out)
    assert s["frame"] == "solution t=0.5" and "file: mm" in s["length_unit"]
    assert "duplicated points merged" in " ".join(s["warnings"])
    with RawDataset(tmp_path / "c.h5") as ds:
        assert ds.n_nodes == 20 and ds.rest.max() == pytest.approx(0.02)
        np.testing.assert_allclose(ds.commands[:, 0], [1, 0.5])


def test_help_teaches(cli):
    code, out, _ = cli("ingest", "--help")
    assert code == 0
    for flag in (
        "--abaqus",
        "--comsol",
        "--paper-csv",
        "--controls",
        "--rest",
        "--length-unit",
        "--mech",
        "--jobs",
        "--shard",
        "--merge",
        "--skip-bad",
        "--strict",
        "--step",
        "--abaqus-frame",
        "--solution",
        "--format",
        "--json",
        "--match",
    ):
        assert flag in out
    assert "smnet ingest --abaqus out/*.rpt --controls inputs.csv -o raw.h5" in out


def test_different_rest_geometry_is_refused(cli, batch):
    """Same labels, other mesh: COORD - U disagrees with the first trial."""
    _corrupt(batch, "trial_003.rpt", lambda b: _edit_row(b, 6, lambda t: t[:5] + [b"99."] + t[6:]))
    code, _, err = cli(
        "ingest", *_files(batch), "--controls", batch / "inputs.csv", "-o", batch / "raw.h5"
    )
    assert code == 1 and "trial_003.rpt: rest positions differ from trial_001.rpt" in err
    assert "FINGER-1.6" in err and "--rest coord" in err and _nothing_written(batch)


def test_strict_and_forced_format(cli, batch, fixtures):
    reg = batch / "reg"
    reg.mkdir()
    shutil.copy(fixtures / "ingest" / "abaqus_regions_novalue.rpt", reg / "t1.dat")
    (batch / "one.csv").write_text("0.5,-0.2\n")
    code, out, err = cli(
        "ingest",
        reg / "t1.dat",
        "--controls",
        batch / "one.csv",
        "-o",
        batch / "r.h5",
        "--format",
        "abaqus-rpt",
        "--json",
    )
    assert code == 0, err
    assert any("averaged" in w for w in json.loads(out)["warnings"]) and "averaged" in err
    code, _, err = cli(
        "ingest",
        "--abaqus",
        reg / "t1.dat",
        "--controls",
        batch / "one.csv",
        "-o",
        batch / "s.h5",
        "--strict",
    )
    assert code == 1 and "appears 2 times" in err and not (batch / "s.h5").exists()
