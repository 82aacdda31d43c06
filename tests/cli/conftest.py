"""Faulty output places for the CLI tests: a read-only folder, an immutable one, a 1 MB disk.

Root ignores permission bits, so as root these are real mounts (a read-only tmpfs, a small
tmpfs) or `chattr +i`; a test skips when its fault cannot be made here."""

from __future__ import annotations

import os
import subprocess

import pytest


def _quiet() -> dict:
    return {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}


@pytest.fixture
def read_only(tmp_path):
    d = tmp_path / "ro"
    d.mkdir()
    if os.geteuid() != 0:
        d.chmod(0o555)
        yield d
        d.chmod(0o755)
        return
    # 16 MB: the free space a command may check first is there, only no file can be made
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=16m", "tmpfs", str(d)], **_quiet())
    if r.returncode:
        pytest.skip("root ignores chmod, and a read-only tmpfs cannot be mounted here")
    yield d
    subprocess.run(["umount", str(d)], check=True)


@pytest.fixture
def immutable(tmp_path):
    d = tmp_path / "imm"
    d.mkdir()
    if subprocess.run(["chattr", "+i", str(d)], **_quiet()).returncode:
        pytest.skip("chattr +i needs root and a file system that supports it")
    yield d
    subprocess.run(["chattr", "-i", str(d)], check=True)


@pytest.fixture
def tiny_disk(tmp_path):
    d = tmp_path / "full"
    d.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a 1 MB tmpfs needs root (the monkeypatched variant runs everywhere)")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(d)], **_quiet())
    if r.returncode:
        pytest.skip("a tmpfs cannot be mounted here (the monkeypatched variant runs everywhere)")
    yield d
    subprocess.run(["umount", str(d)], check=True)
