"""Shared fixtures. `cli` runs the Typer app in-process and returns (exit_code, stdout, stderr)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from helpers.paths import FIXTURES

os.environ.setdefault("OMP_NUM_THREADS", "1")  # 2-core CI: one thread per test process is faster


@pytest.fixture(autouse=True)
def _no_terminal_size(monkeypatch):
    """pytest-xdist's workers run with COLUMNS=80 LINES=24, a plain run with neither: rich
    tables honour COLUMNS, so every test starts without them (a test of COLUMNS sets it)."""
    monkeypatch.delenv("COLUMNS", raising=False)
    monkeypatch.delenv("LINES", raising=False)


@pytest.fixture
def fixtures() -> Path:
    return FIXTURES


@pytest.fixture
def cli():
    from typer.testing import CliRunner

    from smnet_cli.cli.app import app

    runner = CliRunner()

    def run(*args: str, input: str | bytes | None = None):
        r = runner.invoke(app, [str(a) for a in args], input=input, catch_exceptions=False)
        return r.exit_code, r.stdout, r.stderr

    return run
