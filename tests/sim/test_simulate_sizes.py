"""`smnet simulate` checks the sizes first: a run that cannot fit in memory or on disk is refused
in one line, with the fix, before any work or output."""

from __future__ import annotations

import shutil
from collections import namedtuple

import pytest


def test_too_many_trials_for_memory_is_one_line_before_any_work(cli, tmp_path, monkeypatch):
    from smnet_cli.sim import simulator

    monkeypatch.setattr(simulator, "_available_memory", lambda: 16 * 2**30)  # any machine alike
    monkeypatch.chdir(tmp_path)
    code, _, err = cli("simulate", "thermal", "-n", "100000000", "-o", "big.h5")
    assert code == 2, err
    error = [ln for ln in err.splitlines() if ln.startswith("Error:")]
    assert len(error) == 1 and "memory" in error[0] and "-n 100000000" in error[0], err
    assert "hint:" in err and "fewer trials" in err and "MemoryError" not in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("export", [[], ["--write-abaqus", "doe"]])
def test_outputs_larger_than_the_free_disk_are_refused_first(cli, tmp_path, monkeypatch, export):
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(10**9, 10**9 - 10**6, 10**6))
    monkeypatch.chdir(tmp_path)
    code, _, err = cli("simulate", "thermal", "-n", "1000", *export, "-o", "x.h5")
    assert code == 1, err  # a full disk, as when met while writing, but found before the work
    assert "no space left on device writing" in err and "free there" in err, err
    assert "--shard" in err, err
    assert list(tmp_path.iterdir()) == []  # neither the dataset nor the export folder
