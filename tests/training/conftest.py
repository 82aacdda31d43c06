"""The training tests' tiny models (tests/fixtures/training/smnet_training_tiny.py), registered
in the model table for one test."""

from __future__ import annotations

import pytest

from helpers.paths import FIXTURES


@pytest.fixture
def tiny(monkeypatch):
    pytest.importorskip("torch")
    monkeypatch.syspath_prepend(str(FIXTURES / "training"))
    import smnet_training_tiny as t

    t.registered(monkeypatch)
    return t
