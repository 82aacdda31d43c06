"""Outputs that are sets of files (targets --write-ply, simulate --write-abaqus and
--write-abaqus-inp, reproduce -o DIR/, invert --reproduce and --plot, eval -o) and names too long.

An unwritable folder or a name too long is one line before the work; a full disk or a stop leaves
none of the set (it is written into a hidden folder and put into place at the end); an existing
folder keeps the files it held."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from smnet_cli import atomic, interrupts
from smnet_cli.errors import OutputError
from smnet_cli.io.scans import write_ply

from helpers.runtime_kit import cube_scan

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}
ROW = ",".join(["0.1"] * 152)  # a command for each of thermal's actuators


def _never(*args, **kwargs):
    raise AssertionError("the work started before the output folder was checked")


def _one_error(err: str, *words: str) -> None:
    lines = [x for x in err.splitlines() if x.strip()]
    lines = lines[next((i for i, x in enumerate(lines) if x.startswith("Error: ")), 0) :]
    assert lines and lines[0].startswith("Error: ") and all(w in lines[0] for w in words), err
    assert len(lines) <= 2 and "internal error" not in err and "Traceback" not in err, err
    assert ".tmp" not in err, err  # the output's name, not its stand-in's


def _smnet(*args, stdout=subprocess.PIPE) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "smnet_cli", *map(str, args)]
    return subprocess.run(cmd, stdout=stdout, stderr=subprocess.PIPE, text=True, env=ENV)


@pytest.fixture
def work(tmp_path) -> Path:
    """Inputs (two scans, a commands table) and the single-file outputs, away from the folders
    under test."""
    w = tmp_path / "work"
    w.mkdir()
    rng = np.random.default_rng(7)
    for i in range(2):
        write_ply(w / f"s{i}.ply", cube_scan(rng, 2500, noise=2e-4))
    (w / "cmd.csv").write_text("\n".join([ROW] * 3) + "\n")
    return w


# each case: (the command line for output folder F, what it writes there, the step that is its
# heavy work, the writer each of its files goes through)
CASES = {
    "targets --write-ply": (
        lambda w, f: ["targets", "thermal", "-n", "3", "-o", w / "t.h5", "--write-ply", f],
        ["target_00001.ply", "target_00002.ply", "target_00003.ply"],
        "smnet_cli.sim.targets.write_targets",
        "smnet_cli.io.scans.write_ply",
    ),
    "simulate --write-abaqus": (
        lambda w, f: ["simulate", "thermal", "-n", "3", "-o", w / "a.h5", "--write-abaqus", f],
        ["inputs.csv", "trial_00001.rpt", "trial_00002.rpt", "trial_00003.rpt"],
        "smnet_cli.sim.dataset.write_simulated",
        "smnet_cli.io.fea.export.write_text",
    ),
    "simulate --write-abaqus-inp": (
        lambda w, f: ["simulate", "thermal", "-n", "2", "-o", w / "a.h5", "--write-abaqus-inp", f],
        ["export_report.py", "mesh.inp", "run_all.sh", "trial_00001.inp", "trial_00002.inp"],
        "smnet_cli.sim.dataset.write_simulated",
        "smnet_cli.io.fea.export.write_text",
    ),
    "reproduce -o DIR/": (
        lambda w, f: ["reproduce", w / "cmd.csv", "--mech", "thermal", "-o", f"{f}/"],
        ["row_0001.ply", "row_0002.ply", "row_0003.ply"],
        "smnet_cli.sim.simulator.make_simulator",
        "smnet_cli.io.scans.write_ply",
    ),
    "invert --reproduce": (
        lambda w, f: (
            ["invert", w / "s0.ply", w / "s1.ply", "--mech", "thermal", "-o", w / "c.csv"]
            + ["--method", "network", "--reproduce", f]
        ),
        ["reproduce.csv", "s0.reproduced.ply", "s0.scan.ply", "s1.reproduced.ply", "s1.scan.ply"],
        "smnet_cli.runtime.load_model",
        "smnet_cli.io.scans.write_ply",
    ),
}


@pytest.mark.parametrize("case", [*CASES, "invert --plot"])
def test_a_read_only_output_folder_is_one_line_before_the_work(
    case, read_only, work, cli, monkeypatch
):
    """Before: "internal error: OSError: [Errno 30] Read-only file system" from a mkdir."""
    if case == "invert --plot":
        args = ["invert", work / "s0.ply", "--mech", "thermal", "--plot", read_only / "p"]
        heavy = "smnet_cli.runtime.load_model"
    else:
        make, _, heavy, _ = CASES[case]
        args = make(work, read_only / "out")
    monkeypatch.setattr(heavy, _never)
    code, _, err = cli(*args)
    assert code == 1, err
    _one_error(err, f"{read_only}/", "cannot create files there")
    assert "hint: choose a writable folder" in err
    assert list(read_only.iterdir()) == []


def test_a_name_too_long_is_one_line_before_the_work(cli, tmp_path, monkeypatch):
    """Before: "internal error: OSError: [Errno 36] File name too long"."""
    monkeypatch.setattr("smnet_cli.sim.dataset.write_simulated", _never)
    monkeypatch.setattr("smnet_cli.sim.targets.write_targets", _never)
    long = "a" * 300
    code, _, err = cli("simulate", "thermal", "-n", "2", "-o", tmp_path / f"{long}.h5")
    assert code == 2
    _one_error(err, "file name too long (303 bytes")
    args = ["targets", "thermal", "-n", "2", "-o", tmp_path / "t.h5", "--write-ply"]
    code, _, err = cli(*args, tmp_path / long / "ply")
    assert code == 2
    _one_error(err, "file name too long (300 bytes")
    assert list(tmp_path.iterdir()) == []


def test_a_name_that_fits_gets_a_temporary_name_that_fits(cli, tmp_path):
    out = tmp_path / ("a" * 250 + ".h5")  # 253 bytes: the temporary name cannot add 14
    code, _, err = cli("simulate", "thermal", "-n", "2", "-o", out)
    assert code == 0, err
    assert [p.name for p in tmp_path.iterdir()] == [out.name]


def _failing(monkeypatch, writer: str, at: int, fail) -> None:
    """The writer's call number `at` runs `fail(path)` instead."""
    module, name = writer.rsplit(".", 1)
    real = getattr(sys.modules[module], name)
    calls = [0]

    def write(path, *args, **kwargs):
        calls[0] += 1
        if calls[0] == at:
            return fail(path)
        return real(path, *args, **kwargs)

    monkeypatch.setattr(writer, write)


def _disk_full(path):
    with atomic.atomic_open(path, "wb"):
        raise OSError(errno.ENOSPC, "No space left on device")


@pytest.mark.parametrize("existing", [False, True], ids=["new", "existing"])
@pytest.mark.parametrize("case", CASES)
def test_a_full_disk_leaves_none_of_the_set(case, existing, work, tmp_path, cli, monkeypatch):
    """Before: the files written before the disk filled up stayed (2 to 46 of a set)."""
    make, names, _, writer = CASES[case]
    out = tmp_path / "out"
    if existing:
        out.mkdir()
        (out / "keep.txt").write_text("an earlier file")
    _failing(monkeypatch, writer, 3, _disk_full)
    code, _, err = cli(*make(work, out))
    assert code == 1, err
    _one_error(err, f"no space left on device writing {out}/")
    assert sorted(p.name for p in tmp_path.iterdir()) == (["out", "work"] if existing else ["work"])
    if existing:
        assert [p.name for p in out.iterdir()] == ["keep.txt"]
    monkeypatch.undo()
    code, _, err = cli(*make(work, out), "--force")
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == sorted(names + ["keep.txt"] * existing)


def test_an_existing_folder_keeps_its_files_and_refuses_a_clash(work, tmp_path, cli, monkeypatch):
    make, names, heavy, _ = CASES["targets --write-ply"]
    out = tmp_path / "out"
    out.mkdir()
    (out / names[1]).write_text("a scan of an earlier run")
    with monkeypatch.context() as m:
        m.setattr(heavy, _never)
        code, _, err = cli(*make(work, out))
    assert code == 2 and f"{out / names[1]}: output exists" in err
    code, _, err = cli(*make(work, out), "--force")
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == names
    assert (out / names[1]).read_bytes().startswith(b"ply\n")


def _stop(path):
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(0.05)


@pytest.mark.parametrize("case", CASES)
def test_a_stop_during_the_set_leaves_nothing(case, work, tmp_path, cli, monkeypatch):
    """Before: SIGINT/SIGTERM left the output folder, empty or with part of the set."""
    make, _, _, writer = CASES[case]
    _failing(monkeypatch, writer, 2, _stop)
    code, _, err = cli(*make(work, tmp_path / "new" / "out"))
    assert code == 143 and "Terminated" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["work"]


@pytest.mark.parametrize("case", ["targets --write-ply", "simulate --write-abaqus"])
def test_a_stop_after_the_set_is_written_removes_it(case, work, tmp_path, cli, monkeypatch):
    """A signal after "Wrote ...": the run says 143, so what it wrote goes (docs/cluster.md);
    the files an existing folder held stay."""
    make, _, _, _ = CASES[case]
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("an earlier file")
    monkeypatch.setattr(f"smnet_cli.cli.{case.split()[0]}.info", _stop)
    code, _, err = cli(*make(work, out))
    assert code == 143, err
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    assert sorted(p.name for p in work.iterdir()) == ["cmd.csv", "s0.ply", "s1.ply"]
    code, _, err = cli(*make(work, tmp_path / "new" / "out"))
    assert code == 143, err
    assert not (tmp_path / "new").exists()  # the folder, and the parent made for it


class _Zero:
    """A predictor that answers zeros (eval's outputs need no real model)."""

    model_name, config = "pointnet", {}

    def __init__(self, n_actuators: int):
        self.n = n_actuators

    def __call__(self, batch):
        return np.zeros((len(next(iter(batch.values()))), self.n))


@pytest.fixture
def trainset(tmp_path, cli) -> Path:
    from helpers.grid_raw import make_raw

    raw = make_raw(tmp_path / "raw.h5", trials=24)
    out = tmp_path / "t.h5"
    code, _, err = cli("preprocess", raw, "-o", out, "--points", "64", "--test", "6", "-q")
    assert code == 0, err
    return out


def test_eval_outputs_arrive_together_or_not_at_all(trainset, tmp_path, monkeypatch):
    """Before: a stop (or a full disk) during eval -o left the folder, empty or partial."""
    from smnet_cli.evaluation.report import eval_report
    from smnet_cli.structure.batches import TrainData

    data = TrainData.open(trainset)
    out = tmp_path / "eval"
    previous = interrupts.install()
    try:
        with monkeypatch.context() as m:
            _failing(m, "smnet_cli.evaluation.report.atomic_open", 2, _stop)
            with pytest.raises(interrupts.Terminated):
                eval_report(_Zero(data.n_actuators), data, out, split="test")
    finally:
        interrupts.restore(previous)
    assert not out.exists()
    with monkeypatch.context() as m:
        _failing(m, "smnet_cli.evaluation.report.atomic_open", 2, _disk_full)
        with pytest.raises(OutputError, match=f"no space left on device writing {out}/scores.json"):
            eval_report(_Zero(data.n_actuators), data, out, split="test")
    assert not out.exists()
    summary = eval_report(_Zero(data.n_actuators), data, out, split="test")
    assert summary["files"]["scores"] == str(out / "scores.json")  # where it is, not was
    assert sorted(p.name for p in out.iterdir()) == [
        "actuator_error.png",
        "predictions.csv",
        "scores.json",
    ]


def test_a_short_write_without_errno_on_a_full_disk_names_the_output(tmp_path, monkeypatch):
    """numpy's "N requested and M written" has no errno: it was an internal error."""
    statvfs = os.statvfs(tmp_path)
    full = os.statvfs_result((*statvfs[:4], 0, *statvfs[5:]))  # no free block for users
    monkeypatch.setattr(os, "statvfs", lambda p: full)
    out = tmp_path / "x.npy"
    with pytest.raises(OutputError, match=f"no space left on device writing {out}$"):
        with atomic.atomic_path(out) as tmp, open(tmp, "wb") as f:
            f.write(b"x")
            raise OSError("414960 requested and 262112 written")
    assert list(tmp_path.iterdir()) == []


def test_a_checkpoint_on_a_full_disk_names_the_file(tmp_path, monkeypatch):
    """torch.save turns a failed write into "RuntimeError: ... unexpected pos": `smnet train`
    on a full --project was an internal error."""
    torch = pytest.importorskip("torch")
    from smnet_cli.training import checkpoint

    class Full:
        def __init__(self, f):
            self.f, self.left = f, 1000

        def write(self, data):
            if len(data) > self.left:
                raise OSError(errno.ENOSPC, "No space left on device")
            self.left -= len(data)
            return self.f.write(data)

        def __getattr__(self, name):
            return getattr(self.f, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

    monkeypatch.setattr(checkpoint, "open", lambda p, m: Full(open(p, m)), raising=False)
    payload = {"model_name": "m", "config": {}, "n_actuators": 1}
    payload["state_dict"] = {"w": torch.zeros(10000)}
    out = tmp_path / "last.pt"
    with pytest.raises(OutputError, match=f"no space left on device writing {out}$"):
        checkpoint.save_checkpoint(out, payload)
    assert list(tmp_path.iterdir()) == []


def _fill(disk: Path) -> None:
    with open(disk / "fill", "wb") as f:
        try:
            while True:
                f.write(b"\0" * 65536)
                f.flush()
        except OSError:
            pass


def test_a_real_full_disk_under_a_set_and_stdout(tiny_disk, work):
    """Before: 11 of 40 PLY files stayed; `reproduce -o X.npy` was an internal error; stdout
    sent to a file on the full disk was "cannot write to stdout" without the file."""
    ply = tiny_disk / "ply"
    r = _smnet("targets", "thermal", "-n", "40", "-o", work / "t.h5", "--write-ply", ply)
    assert r.returncode == 1
    _one_error(r.stderr, f"no space left on device writing {ply}/target_000")
    (work / "cmd40.csv").write_text("\n".join([ROW] * 40) + "\n")
    r = _smnet("reproduce", work / "cmd40.csv", "--mech", "thermal", "-o", tiny_disk / "x.npy")
    assert r.returncode == 1
    _one_error(r.stderr, f"no space left on device writing {tiny_disk / 'x.npy'}")
    assert list(tiny_disk.iterdir()) == []
    _fill(tiny_disk)
    with open(tiny_disk / "out.json", "w") as f:
        r = _smnet("simulate", "thermal", "-n", "2", "-o", work / "a.h5", "--json", stdout=f)
    assert r.returncode == 1
    _one_error(r.stderr, f"cannot write to stdout ({tiny_disk / 'out.json'}): no space left")
    with open(tiny_disk / "out.txt", "w") as f:
        r = _smnet("devices", stdout=f)
    assert r.returncode == 1
    _one_error(r.stderr, f"cannot write to stdout ({tiny_disk / 'out.txt'})")
