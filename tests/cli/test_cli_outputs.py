"""Outputs that cannot be written: refused before the work with a one-line error that says what
is wrong; a full disk is exit 1 naming the output, with nothing left; sinks are written."""

from __future__ import annotations

import errno
import os
import stat
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from smnet_cli import atomic
from smnet_cli.errors import OutputError
from smnet_cli.io.datasets.guarded import GuardedFile

from helpers.grid_raw import make_raw

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def _never(*args, **kwargs):
    raise AssertionError("the work started before the output was checked")


def _smnet(*args, stdout=subprocess.PIPE) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "smnet_cli", *map(str, args)],
        stdout=stdout,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        timeout=300,
    )


def _one_error(err: str, *words: str) -> None:
    lines = [x for x in err.splitlines() if x.strip()]
    assert lines[0].startswith("Error: ") and all(w in lines[0] for w in words), err
    assert len(lines) <= 2 and "internal error" not in err and "Traceback" not in err, err


# -- unwritable folders ----------------------------------------------------------------------------
@pytest.fixture
def raw(tmp_path) -> Path:
    return make_raw(tmp_path / "raw.h5", trials=24)


def test_a_folder_that_refuses_files_is_reported_before_the_work(cli, tmp_path, raw, monkeypatch):
    # what a read-only mount, an immutable folder or missing permissions do, for any user
    def refuse(folder):
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(atomic, "_probe", refuse)
    monkeypatch.setattr("smnet_cli.sim.dataset.write_simulated", _never)
    monkeypatch.setattr("smnet_cli.preprocess.dataset._run", _never)
    out = tmp_path / "out" / "a.h5"
    out.parent.mkdir()
    code, _, err = cli("simulate", "thermal", "-n", "5", "-o", out)
    assert code == 1
    _one_error(err, f"{out}: cannot create files in folder {out.parent}: permission denied")
    code, _, err = cli("preprocess", raw, "-o", out)
    assert code == 1 and "cannot create files in folder" in err
    assert list(out.parent.iterdir()) == []


@pytest.mark.parametrize("folder", ["read_only", "immutable"])
def test_read_only_and_immutable_folders(folder, request, cli, raw, monkeypatch):
    d = request.getfixturevalue(folder)
    monkeypatch.setattr("smnet_cli.sim.dataset.write_simulated", _never)
    code, _, err = cli("simulate", "thermal", "-n", "5", "-o", d / "a.h5")
    assert code == 1
    _one_error(err, f"cannot create files in folder {d}")
    code, _, err = cli("preprocess", raw, "-o", d / "t.h5")
    assert code == 1 and "cannot create files in folder" in err
    assert list(d.iterdir()) == []


def test_an_existing_folder_is_not_a_file_even_with_force(cli, tmp_path):
    for extra in ([], ["--force"]):
        code, _, err = cli("simulate", "thermal", "-n", "5", "-o", tmp_path, *extra)
        assert code == 2 and "is a folder, not a file" in err and "--force" not in err, err


def test_a_file_as_folder_is_named(cli, tmp_path):
    (tmp_path / "f").write_text("x")
    code, _, err = cli("simulate", "thermal", "-n", "5", "-o", tmp_path / "f" / "a.h5")
    assert code == 2 and "is not a folder" in err


# -- sinks ---------------------------------------------------------------------------------------
def test_dev_null_is_a_sink(cli, raw):
    code, _, err = cli("simulate", "thermal", "-n", "5", "-o", os.devnull)
    assert code == 0, err
    code, _, err = cli("preprocess", raw, "-o", os.devnull, "--points", "64")
    assert code == 0, err
    assert stat.S_ISCHR(os.stat(os.devnull).st_mode)  # still the device, never renamed over


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="POSIX FIFOs")
def test_a_fifo_gets_the_whole_file(cli, tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = bytearray()

    def read():
        with open(fifo, "rb") as f:
            got.extend(f.read())

    reader = threading.Thread(target=read)
    reader.start()
    code, _, err = cli("simulate", "thermal", "-n", "5", "-o", fifo)
    reader.join(30)
    assert code == 0, err
    assert bytes(got[:8]) == b"\x89HDF\r\n\x1a\n" and len(got) > 5 * 3458 * 12
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe"]


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_stdout_is_one_line_and_checked_first(tmp_path):
    out = tmp_path / "a.h5"
    with open("/dev/full", "w") as full:
        r = _smnet("simulate", "thermal", "-n", "5", "-o", out, "--json", stdout=full)
        assert r.returncode == 1
        _one_error(r.stderr, "cannot write to stdout: no space left on device")
        assert not out.exists()  # refused before the work
        r = _smnet("devices", stdout=full)  # a table, found full only when written
    assert r.returncode == 1
    _one_error(r.stderr, "cannot write to stdout")


# -- full disks ------------------------------------------------------------------------------------
def _disk_of(monkeypatch, budget: int) -> None:
    """Writes through `os.pwrite` (what HDF5's file goes through) fail once `budget` is spent."""
    real, left = os.pwrite, [budget]

    def pwrite(fd, data, offset):
        if left[0] <= 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        n = min(len(data), left[0])
        left[0] -= n
        return real(fd, bytes(data[:n]), offset)

    monkeypatch.setattr(os, "pwrite", pwrite)


def test_a_full_disk_is_one_line_naming_the_output(cli, tmp_path, raw, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    _disk_of(monkeypatch, 200_000)
    code, _, err = cli("simulate", "thermal", "-n", "50", "-o", out / "a.h5")
    assert code == 1
    _one_error(err, f"no space left on device writing {out / 'a.h5'}")
    _disk_of(monkeypatch, 20_000)
    code, _, err = cli("preprocess", raw, "-o", out / "t.h5", "--points", "256")
    assert code == 1
    _one_error(err, f"no space left on device writing {out / 't.h5'}")
    assert list(out.iterdir()) == []  # no final file, no hidden temporary


def test_guarded_file_reads_what_the_disk_refused(tmp_path, monkeypatch):
    g = GuardedFile(tmp_path / "g")
    _disk_of(monkeypatch, 70_000)
    data = bytes(range(256)) * 400  # 102,400 bytes
    g.seek(10)
    assert g.write(data) == len(data) and g.error is not None and g.error.errno == errno.ENOSPC
    g.seek(5)
    g.write(b"xyz")  # rewrites the start, on disk
    g.seek(0)
    buf = bytearray(len(data) + 10)
    assert g.readinto(buf) == len(buf)
    assert buf[:5] == bytes(5) and buf[5:8] == b"xyz" and buf[8:10] == bytes(2)
    assert buf[10:] == data
    assert g.seek(0, os.SEEK_END) == len(data) + 10
    g.close()


def test_text_outputs_on_a_full_disk(tmp_path):
    p = tmp_path / "a.csv"
    with pytest.raises(OutputError, match="no space left on device writing .*a.csv"):
        with atomic.atomic_open(p) as f:
            f.write("x")
            raise OSError(errno.ENOSPC, "No space left on device")
    assert list(tmp_path.iterdir()) == []


def test_a_real_full_disk(tiny_disk, tmp_path):
    """Before: simulate crashed in HDF5 (exit 139) leaving its temporary file; preprocess left a
    corrupt file under the final name."""
    # 22 trials pass simulate's free-space check before the work, and fill the disk while written
    r = _smnet("simulate", "thermal", "-n", "22", "-o", tiny_disk / "a.h5")
    assert r.returncode == 1
    _one_error(r.stderr, f"no space left on device writing {tiny_disk / 'a.h5'}")
    raw = make_raw(tmp_path / "raw.h5", trials=400)
    r = _smnet("preprocess", raw, "-o", tiny_disk / "t.h5", "--points", "512")
    assert r.returncode == 1
    _one_error(r.stderr, f"no space left on device writing {tiny_disk / 't.h5'}")
    assert list(tiny_disk.iterdir()) == []
