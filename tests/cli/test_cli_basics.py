"""The CLI skeleton: version, help flags, error conventions, atomic writes."""

from __future__ import annotations

import pytest

from smnet_cli import __version__
from smnet_cli.atomic import atomic_open
from smnet_cli.errors import OutputExistsError


def test_version(cli):
    code, out, _ = cli("--version")
    assert code == 0 and out.strip() == f"smnet {__version__}"


@pytest.mark.parametrize("flag", ["-h", "--help"])
def test_help(cli, flag):
    code, out, _ = cli(flag)
    assert code == 0 and "Usage" in out


def test_atomic_open_never_clobbers(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("precious")
    with pytest.raises(OutputExistsError):
        with atomic_open(target) as f:
            f.write("new")
    assert target.read_text() == "precious"


def test_atomic_open_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.txt"
    with pytest.raises(RuntimeError):
        with atomic_open(target) as f:
            f.write("half")
            raise RuntimeError("killed")
    assert list(tmp_path.iterdir()) == []


def test_atomic_open_force_overwrites(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with atomic_open(target, force=True) as f:
        f.write("new")
    assert target.read_text() == "new"
