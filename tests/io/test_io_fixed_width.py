"""The bulk parser of fixed-width tables: exactly `float()`'s values, or None (never a guess)."""

from __future__ import annotations

import io

import numpy as np
import pytest

from smnet_cli.io.fea import abaqus_rpt, fixed_width
from smnet_cli.io.fea.abaqus_rpt_writer import format_block


def _block(tokens: list[str], ncols: int, newline: str = "\n") -> bytes:
    rows = [
        "".join(t.rjust(16) for t in tokens[i : i + ncols]) + newline
        for i in range(0, len(tokens), ncols)
    ]
    return "".join(rows).encode()


def _random_tokens(n: int, seed: int = 0) -> list[str]:
    rng = np.random.default_rng(seed)
    out = []
    formats = ["%.6g", "%.9g", "%.3E", "%.6f", "%.1f", "%.12g", "%.5e", "%.7G", "%d"]
    while len(out) < n:
        v = rng.normal() * 10.0 ** rng.integers(-9, 9)
        f = formats[rng.integers(len(formats))]
        t = str(int(v)) if f == "%d" else f % v
        if len(t) <= 16:
            out.append(t)
    return out


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_values_are_exactly_floats(newline):
    toks = _random_tokens(8000) + ["0.", "-.5", "+3", "1e22", "1.E-3", "-0", "12345678901234.5"]
    toks += ["1"] * (-len(toks) % 4)
    got = fixed_width.parse(_block(toks, 4, newline), 4)
    assert got is not None
    want = np.array([float(t) for t in toks]).reshape(-1, 4)
    assert np.array_equal(got, want)  # bit for bit, as strtod rounds
    assert np.array_equal(np.signbit(got), np.signbit(want))


@pytest.mark.parametrize(
    "token",
    ["1.5.3", "1-5", "-1E", "NaN", "NoValue", "1e99", "--1", ".", "E5", "9007199254740993", "1,5"],
)
def test_anything_else_is_left_to_the_careful_parser(token):
    assert fixed_width.parse(_block(["1", token], 2), 2) is None


def test_other_layouts_are_declined():
    assert fixed_width.parse(b"  1  2\n 3   4\n", 2) is None  # ...columns that move are not
    assert fixed_width.parse(b"   1   2\n   3   4", 2) is None  # no final newline
    assert fixed_width.parse(b"   1   2   3\n", 2) is None  # a column too many


def test_report_reader_agrees_with_loadtxt(monkeypatch):
    """A whole report read with the fast path equals the same report read with np.loadtxt."""
    rng = np.random.default_rng(1)
    labels = np.arange(1, 301)
    u = rng.normal(scale=1e-3, size=(300, 3)) * 10.0 ** rng.integers(-4, 2, size=(300, 1))
    text = format_block([("PART-1-1", labels, u, rng.uniform(0, 60, (300, 3)) + u)], exact=False)
    fast = abaqus_rpt.read_buffer(text, "t.rpt")
    monkeypatch.setattr(fixed_width, "parse", lambda block, ncols: None)
    slow = abaqus_rpt.read_buffer(text, "t.rpt")
    assert np.array_equal(fast.u, slow.u) and np.array_equal(fast.coord, slow.coord)
    assert np.array_equal(fast.labels, slow.labels)
    rows = [ln for ln in text.splitlines() if ln.strip()[:1].isdigit() and len(ln.split()) == 8]
    ref = np.loadtxt(io.StringIO("\n".join(rows)))
    assert np.array_equal(fast.u, ref[:, 2:5])
