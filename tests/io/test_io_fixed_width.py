"""The bulk parser of fixed-width tables: exactly `float()`'s values, or None (never a guess)."""

from __future__ import annotations

import io

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smnet_cli.io.fea import abaqus_rpt, fixed_width
from smnet_cli.io.fea.abaqus_rpt_writer import format_block

# the C loop (built by setup.py where a compiler is at hand) and the numpy fallback: one rule
ENGINES = [
    "numpy",
    pytest.param(
        "c",
        marks=pytest.mark.skipif(fixed_width._c is None, reason="C parser not built (no compiler)"),
    ),
]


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


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_values_are_exactly_floats(newline, engine):
    toks = _random_tokens(8000) + ["0.", "-.5", "+3", "1e22", "1.E-3", "-0", "12345678901234.5"]
    toks += ["1"] * (-len(toks) % 4)
    got = fixed_width.parse(_block(toks, 4, newline), 4, engine=engine)
    assert got is not None
    want = np.array([float(t) for t in toks]).reshape(-1, 4)
    assert np.array_equal(got, want)  # bit for bit, as strtod rounds
    assert np.array_equal(np.signbit(got), np.signbit(want))


@pytest.mark.parametrize(
    "token",
    ["1.5.3", "1-5", "-1E", "NaN", "NoValue", "1e99", "--1", ".", "E5", "9007199254740993", "1,5"],
)
@pytest.mark.parametrize("engine", ENGINES)
def test_anything_else_is_left_to_the_careful_parser(token, engine):
    assert fixed_width.parse(_block(["1", token], 2), 2, engine=engine) is None
    # ...in any row and column, not only the first
    toks = ["1.5"] * 40
    toks[37] = token
    assert fixed_width.parse(_block(toks, 4), 4, engine=engine) is None


@pytest.mark.parametrize("engine", ENGINES)
def test_other_layouts_are_declined(engine):
    for text in (
        b"  1  2\n 3   4\n",  # ...columns that move are not
        b"   1   2\n   3   4",  # no final newline
        b"   1   2   3\n",  # a column too many
        b"   1   2\n  3 4 \n",  # a gap inside a field
    ):
        assert fixed_width.parse(text, 2, engine=engine) is None, text


_TOKEN = st.from_regex(r"[+-]?[0-9]{0,9}\.?[0-9]{0,7}([eE][+-]?[0-9]{1,3})?", fullmatch=True)


@pytest.mark.skipif(fixed_width._c is None, reason="C parser not built (no compiler)")
@settings(max_examples=300, deadline=None)
@given(st.lists(_TOKEN.filter(lambda t: len(t) <= 16), min_size=2, max_size=12))
def test_c_and_numpy_agree_with_float_on_any_token(tokens):
    """Same values as float() where both accept, the same verdict (a value or None) always."""
    tokens = tokens[: len(tokens) // 2 * 2]
    block = _block(tokens, 2)
    c, py = (fixed_width.parse(block, 2, engine=e) for e in ("c", "numpy"))
    assert (c is None) == (py is None), tokens
    if c is not None:
        want = np.array([float(t) for t in tokens]).reshape(-1, 2)
        assert np.array_equal(c, want) and np.array_equal(np.signbit(c), np.signbit(want))
        assert np.array_equal(c, py)


@pytest.mark.skipif(fixed_width._c is None, reason="C parser not built (no compiler)")
def test_kept_columns_only_are_written():
    toks = _random_tokens(400, seed=3)
    got = fixed_width.parse(_block(toks, 8), 8, keep=[0, 2, 7], engine="c")
    want = np.array([float(t) for t in toks]).reshape(-1, 8)
    assert np.array_equal(got[:, [0, 2, 7]], want[:, [0, 2, 7]])
    assert np.isnan(got[:, [1, 3, 4, 5, 6]]).all()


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
