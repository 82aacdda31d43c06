"""A job stopped with SIGINT or SIGTERM (Ctrl-C, SLURM, kill) exits 130/143 and leaves nothing.

Real `python -m smnet_cli` processes get the signal at random moments: during the imports, the
counting pass, inside HDF5 writes (where a raise used to be swallowed by h5py's weakref callbacks,
and the run went on to exit 0), inside worker pools (`preprocess -j 2`), at the commit.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}
CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("raw") / "raw.h5"
    r = subprocess.run(
        [sys.executable, "-m", "smnet_cli", "simulate", "thermal", "-n", "1500", "-q", "-o", path],
        env=ENV,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    return path


def _handlers_installed(pid: int) -> bool:
    """SIGTERM is caught: smnet's handlers are in place (Linux /proc; elsewhere assume so)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return True
    caught = int(next(x for x in status.splitlines() if x.startswith("SigCgt:")).split()[1], 16)
    return bool(caught & (1 << (signal.SIGTERM - 1)))


def _children(pid: int) -> list[int]:
    try:
        return [int(x) for x in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _sigint_default() -> None:
    """In the child: SIGINT as a terminal gives it. A suite started in the background of a
    script (`cmd &`, nohup) inherits SIGINT ignored, and smnet keeps an ignored signal ignored,
    as POSIX tools do, so the stop under test would never arrive."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def stop_at_random(
    args: list[str], folder: Path, sig: int, delay: float, group: bool, ready=lambda: True
) -> None:
    """Run `smnet ARGS`, send `sig` `delay` seconds after its handlers are in place and
    `ready()` holds (to the whole process group, as a terminal's Ctrl-C, when `group`), check
    the exit and the folder."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "smnet_cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        start_new_session=group,
        preexec_fn=_sigint_default,
    )
    deadline = time.monotonic() + 60
    while not (_handlers_installed(proc.pid) and ready()):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.01)
    time.sleep(delay)
    kids = _children(proc.pid)
    assert proc.poll() is None, f"finished before the signal ({delay:.2f} s): make the run longer"
    if group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    what = f"{' '.join(args)}: {signal.Signals(sig).name} after {delay:.2f} s"
    assert proc.returncode == CODES[sig], f"{what}: exit {proc.returncode}\n{err}"
    assert "Traceback" not in err and "Exception ignored" not in err, f"{what}\n{err}"
    assert sorted(p.name for p in folder.iterdir()) == [], what  # no output, no .NAME.*.tmp
    time.sleep(0.1)
    assert [k for k in kids if _alive(k)] == [], f"{what}: workers outlived the command"


def _runs(raw: Path, folder: Path, n: int, seed: int):
    """(args, signal, delay, group) for `n` runs across both signals and both commands."""
    rng = random.Random(seed)
    out = str(folder / "out.h5")
    commands = [
        ["simulate", "thermal", "-n", "20000", "-o", out],
        ["simulate", "thermal", "-n", "20000", "--compression", "gzip", "-o", out],
        ["preprocess", str(raw), "-j", "2", "-o", out],
        ["preprocess", str(raw), "-j", "2", "--points", "512", "-o", out],
    ]
    for i in range(n):
        sig = (signal.SIGINT, signal.SIGTERM)[i % 2]
        yield commands[(i // 2) % len(commands)], sig, rng.uniform(0.0, 1.2), i % 3 == 2


def test_stop_signals_at_random_moments_leave_nothing(raw, tmp_path):
    for args, sig, delay, group in _runs(raw, tmp_path, 12, seed=int(time.time())):
        stop_at_random(args, tmp_path, sig, delay, group)


@pytest.mark.slow
def test_stop_signals_sweep(raw, tmp_path):
    for args, sig, delay, group in _runs(raw, tmp_path, 48, seed=1):
        stop_at_random(args, tmp_path, sig, delay, group)


def test_a_set_of_files_stopped_at_random_moments_leaves_no_folder(tmp_path):
    """--write-ply and --write-abaqus write a file per target or trial: a stop used to leave the
    folder with part of the set (or empty); now neither it nor its hidden stand-in stays."""
    rng = random.Random()
    runs = [
        ["targets", "thermal", "-n", "400", "-o", str(tmp_path / "t.h5")]
        + ["--write-ply", str(tmp_path / "ply")],
        ["simulate", "thermal", "-n", "400", "-o", str(tmp_path / "a.h5")]
        + ["--write-abaqus", str(tmp_path / "new" / "abaqus")],
    ]
    for i, args in enumerate(runs * 2):
        sig = (signal.SIGINT, signal.SIGTERM)[i % 2]
        writing = lambda: any(tmp_path.iterdir())  # noqa: E731  the set's folder, or a stand-in
        stop_at_random(args, tmp_path, sig, rng.uniform(0.0, 0.6), i == 3, writing)


def test_sigterm_removes_the_temporary_output(tmp_path):
    out = tmp_path / "raw.h5"
    # thermal-nl solves FEA per trial: slow enough to be stopped half-way
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "smnet_cli",
            "simulate",
            "thermal-nl",
            "-n",
            "400",
            "--fea-mesh",
            "1",
            "-o",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    deadline = time.monotonic() + 60
    while not any(p.name.endswith(".tmp") for p in tmp_path.iterdir()):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "Terminated" in err
    assert list(tmp_path.iterdir()) == []  # neither raw.h5 nor its temporary file


def test_a_signal_swallowed_by_the_interpreter_is_raised_at_the_next_check():
    """The handler's raise inside a weakref callback is lost; the record is not."""
    import weakref

    from smnet_cli import interrupts

    class Box:
        pass

    previous = interrupts.install()
    try:
        box = Box()
        weakref.finalize(box, os.kill, os.getpid(), signal.SIGTERM)  # raised inside a callback
        try:
            del box  # "Exception ignored" would be all, before
            time.sleep(0.05)
        except interrupts.Terminated:
            pass  # the handler ran outside the callback this time: raised at once
        assert interrupts.pending() == signal.SIGTERM
        with pytest.raises(interrupts.Terminated) as e:
            interrupts.check()
        assert e.value.exit_code == 143
        with interrupts.deferred(check_after=False):
            os.kill(os.getpid(), signal.SIGINT)  # recorded only: not raised inside the block
            time.sleep(0.05)
    finally:
        interrupts.restore(previous)


def test_a_signal_after_the_commit_still_leaves_no_output(cli, tmp_path, monkeypatch):
    """The output is renamed into place, then SIGTERM comes while the summary is printed: the
    run says 143, so the file it committed goes too (a rerun must not find it "exists")."""

    def killed(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)

    monkeypatch.setattr("smnet_cli.cli.simulate.info", killed)
    code, _, err = cli("simulate", "thermal", "-n", "5", "-o", tmp_path / "a.h5")
    assert code == 143 and "Terminated" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.torch
def _last_epoch(metrics) -> float:
    """The epoch of metrics.csv's last row (0 when there is none yet)."""
    try:
        rows = metrics.read_text().splitlines()[1:]
    except OSError:
        return 0.0
    return float(rows[-1].split(",")[0]) if rows else 0.0


def test_a_stopped_training_keeps_its_finished_epochs_for_resume(tmp_path):
    """`smnet train` stopped mid-run (SLURM's SIGTERM, Ctrl-C) after an epoch: the run folder
    stays (config, metrics, best.pt, last.pt), so `--resume` continues it. The stop used to remove
    every file the command had committed, hours of training with them; and, with --eval-every,
    the metrics.csv (and best.pt) rewritten by an evaluation inside the next epoch."""
    pytest.importorskip("torch")

    def smnet(*args, **kw):
        cmd = [sys.executable, "-m", "smnet_cli", *map(str, args)]
        return subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=300, **kw)

    assert (
        smnet("simulate", "pneumatic", "-n", "60", "-q", "-o", tmp_path / "raw.h5").returncode == 0
    )
    r = smnet(
        "preprocess",
        tmp_path / "raw.h5",
        "-o",
        tmp_path / "t.h5",
        "--points",
        "256",
        "--test",
        "10",
        "-q",
    )
    assert r.returncode == 0, r.stderr
    run = tmp_path / "runs" / "anchored" / "x"
    cmd = [
        sys.executable,
        "-m",
        "smnet_cli",
        "train",
        str(tmp_path / "t.h5"),
        "--model",
        "anchored",
        "--epochs",
        "500",
        "--threads",
        "1",
        "--project",
        str(tmp_path / "runs"),
        "--name",
        "x",
        "--eval-every",
        "0.003",  # minutes: test rows inside epochs too
    ]

    def ready(proc):
        for line in proc.stdout:  # the first finished epoch
            if line.startswith("epoch 1/"):
                break
        _wait_for(lambda: (run / "last.pt").is_file())  # the line first, then its checkpoint
        for line in proc.stdout:  # an evaluation inside the next epoch (a fractional row)
            if line.startswith("epoch 1.") or line.startswith("epoch 2/"):
                break
        # the line comes first, then metrics.csv with that row
        _wait_for(lambda: _last_epoch(run / "metrics.csv") > 1)

    rest = _terminated(cmd, ready)
    assert "Terminated" in rest, rest
    assert {"config.json", "metrics.csv", "best.pt", "last.pt"} <= {p.name for p in run.iterdir()}
    assert _last_epoch(run / "metrics.csv") > 1  # rows measured after the checkpoint stay too
    r = smnet("train", "--resume", run, "--epochs", "3", "--threads", "1")
    assert r.returncode == 0, r.stderr
    assert "epoch 3/3" in r.stderr + r.stdout


def test_a_training_stopped_inside_its_first_epoch_keeps_its_scored_rows_and_cache(tmp_path):
    """An epoch of a large set can take an hour on a CPU: a stop inside the first one, after an
    evaluation (--eval-every), keeps the run folder (config, metrics.csv, best.pt) and the
    structure cache it computed, which used to go with the stopped command's outputs."""
    pytest.importorskip("torch")

    def smnet(*args):
        cmd = [sys.executable, "-m", "smnet_cli", *map(str, args)]
        return subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=300)

    assert (
        smnet("simulate", "pneumatic", "-n", "60", "-q", "-o", tmp_path / "raw.h5").returncode == 0
    )
    r = smnet("preprocess", tmp_path / "raw.h5", "-o", tmp_path / "t.h5", "--points", "256", "-q")
    assert r.returncode == 0, r.stderr
    run = tmp_path / "runs" / "anchored" / "x"
    cmd = [sys.executable, "-m", "smnet_cli", "train", str(tmp_path / "t.h5"), "--model"]
    cmd += ["anchored", "--batch-size", "1", "--epochs", "500", "--threads", "1", "--project"]
    cmd += [str(tmp_path / "runs"), "--name", "x", "--eval-every", "0.003"]

    def ready(proc):
        for line in proc.stdout:  # an evaluation inside the first epoch: "epoch 0.x/500"
            if line.startswith("epoch 0."):
                break
        _wait_for(lambda: (run / "best.pt").is_file())  # the line comes first, then best.pt

    rest = _terminated(cmd, ready)
    assert "Terminated" in rest, rest
    names = {p.name for p in run.iterdir()}
    assert {"config.json", "metrics.csv", "best.pt"} <= names and "last.pt" not in names
    assert len(list((tmp_path / "t.smnet-cache").glob("anchored-*.h5"))) == 1


def _wait_for(done, tries=300):
    for _ in range(tries):
        if done():
            return
        time.sleep(0.05)


def _terminated(cmd, ready):
    """Start `cmd`, wait for ready(proc), send SIGTERM; return the rest of its output."""
    proc = subprocess.Popen(
        cmd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        ready(proc)
        proc.send_signal(signal.SIGTERM)
        rest, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, rest
    return rest


WRAPPED_STOP = """
import os, signal, sys, time, types
from smnet_cli import interrupts

def wrapped_stop(*args, **kwargs):
    # a stop whose raise lands in code that wraps it, as a dataclass's __set_name__ does
    try:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(1)
    except interrupts.Terminated as e:
        raise RuntimeError("Error calling __set_name__") from e

class Importing(types.ModuleType):
    def __getattr__(self, name):
        wrapped_stop()

if sys.argv[1] == "start-up":
    sys.modules["smnet_cli.cli.app"] = Importing("smnet_cli.cli.app")
    from smnet_cli.cli import main
else:
    import smnet_cli.cli.simulate
    from smnet_cli.cli.app import main
    smnet_cli.cli.simulate.info = wrapped_stop
sys.argv = ["smnet", "simulate", "thermal", "-n", "5", "-o", sys.argv[2]]
main()
"""


@pytest.mark.parametrize("moment", ["start-up", "command"])
def test_a_stop_wrapped_in_another_exception_still_exits_143(tmp_path, moment):
    """SIGTERM during the imports once landed in a dataclass's `__set_name__`, which re-raised
    it as a RuntimeError: the run exited 1 with a traceback instead of 143."""
    r = subprocess.run(
        [sys.executable, "-c", WRAPPED_STOP, moment, str(tmp_path / "a.h5")],
        env=ENV,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 143, r.stderr
    assert "Traceback" not in r.stderr and "internal error" not in r.stderr, r.stderr
    assert "Terminated" in r.stderr or moment == "start-up", r.stderr
    assert list(tmp_path.iterdir()) == []
