"""Fast exact parsing of fixed-width numeric tables (Abaqus reports: right-aligned 16-character
columns), in numpy without a per-number call.

`parse(block, ncols)` takes rows of one width and returns the values exactly as `float()` would
(the correctly rounded float64), or None when the block is not of that layout or holds anything
but plain decimals (`NoValue`, 16+ digits, exponents past 1e22): the caller then falls back to
`np.loadtxt` and the row-by-row parser, which name the faulty line.

How: every field is padded to 16 bytes, so each is two uint64 words and per-field positions (the
dot, the `E`, the signs) come from bit tricks instead of reductions over a short axis. The digits,
weighted by their column (one BLAS product), give an exact integer below 2**53; the dot's and the
exponent's positions split it into the mantissa M and the power k, and M * 10**k (M / 10**-k) is
then one correctly rounded operation: the exact fast path of decimal-to-binary conversion
(Clinger 1990), valid for M < 2**53 and |k| <= 22.

The same rule runs in C (`_fixed_width_c.c`, built by setup.py where a compiler is at hand, and
about five times faster: ingest's per-trial cost is mostly this loop); the numpy path below is the
fallback and the reference the tests hold the C one to.
"""

from __future__ import annotations

import numpy as np

try:
    from smnet_cli.io.fea import _fixed_width_c as _c
except ImportError:  # built without a C compiler: the numpy path
    _c = None

_W = 16  # bytes per padded field
_CHUNK = 1024  # rows per pass: ~130 kB per temporary for 8 columns
_P10 = 10.0 ** np.arange(23)  # exact powers of ten
_I10 = 10 ** np.arange(_W + 1, dtype=np.int64)
_ONES = np.uint64(0x0101010101010101)
_RAMP = np.uint64(0x0001020304050607)  # byte i holds 7 - i


def _bytesum(words: np.ndarray) -> np.ndarray:
    """Set bytes (each 0 or 1) per field: (..., 2) uint64 -> (...) int64."""
    s = (words * _ONES) >> np.uint64(56)  # a word's byte sum lands in its top byte
    return (s[..., 0] + s[..., 1]).astype(np.int64)


def _position(words: np.ndarray) -> np.ndarray:
    """Column of the one set byte per field (-1 when none): (..., 2) uint64 -> (...) int64."""
    lo, hi = words[..., 0], words[..., 1]
    col_lo = (lo * _RAMP) >> np.uint64(56)  # sum of (byte set) * (its column) lands on top
    col_hi = (hi * _RAMP) >> np.uint64(56)
    col = np.where(hi != 0, col_hi + np.uint64(8), col_lo).astype(np.int64)
    return np.where((lo | hi) != 0, col, -1)


def _digits(d: np.ndarray) -> np.ndarray:
    """The 16 digit bytes per field (0-9, other columns 0) as one integer: (..., 16) -> (...)."""
    v = d.view(np.uint64)  # (..., 2): the first byte of a word is its most significant digit
    v = (v * np.uint64(2561)) >> np.uint64(8) & np.uint64(0x00FF00FF00FF00FF)  # 2-digit pairs
    v = (v * np.uint64(6553601)) >> np.uint64(16) & np.uint64(0x0000FFFF0000FFFF)  # 4 digits
    v = (v * np.uint64(42949672960001)) >> np.uint64(32)  # 8 digits
    return (v[..., 0] * np.uint64(10**8) + v[..., 1]).astype(np.int64)


def _layout(row: np.ndarray, ncols: int) -> tuple[int, int] | None:
    """(offset, field width) from the first row's token ends, if ncols equal right-aligned fields."""
    ns = row != 32
    ends = np.flatnonzero(ns & ~np.append(ns[1:], False))
    if ends.size != ncols or ends[-1] != row.size - 1:
        return None
    width = int(ends[1] - ends[0]) if ncols > 1 else int(ends[0] + 1)
    off = int(ends[0]) + 1 - width
    if width > _W or off < 0 or np.any(np.diff(ends) != width):
        return None
    return off, width


def parse(
    block: bytes | memoryview, ncols: int, keep: list[int] | None = None, engine: str = "auto"
) -> np.ndarray | None:
    """(rows, ncols) float64 from rows of one width, each ending in a newline; else None.

    A memoryview of a larger buffer is read in place (copying a table costs as much as a
    good part of parsing it). `keep`: the columns wanted; the others are NaN, never parsed.
    `engine`: "c", "numpy", or "auto" (C where it was built)."""
    raw = np.frombuffer(block, dtype=np.uint8)
    nl = np.flatnonzero(raw[:4096] == 10)
    if nl.size == 0 or nl[0] < 1 or raw.size % (nl[0] + 1):
        return None
    w = int(nl[0]) + 1
    n = raw.size // w
    raw = raw.reshape(n, w)
    body = w - 1 - int(raw[0, w - 2] == 13)  # CRLF rows
    if body < 1 or (body < w - 1 and np.any(raw[:, body] != 13)):
        return None
    shape = _layout(raw[0, :body], ncols)
    if shape is None:
        return None
    off, width = shape
    if off and np.any(raw[:, :off] != 32):
        return None
    cols = list(range(ncols)) if keep is None else sorted(set(keep))
    if engine == "c" or (engine == "auto" and _c is not None):
        out = np.full((n, ncols), np.nan)
        bad = _c.parse_fields(raw, out, n, w, off, width, ncols, bytes(cols))
        return out if bad < 0 else None
    runs = _runs(cols)  # contiguous column ranges: copied by slices, not gathered
    out = np.empty((n, ncols))
    out[:, np.setdiff1d(np.arange(ncols), cols)] = np.nan
    table = raw[:, off : off + ncols * width].reshape(n, ncols, width)
    for a in range(0, n, _CHUNK):  # temporaries stay in cache, and off the page-fault path
        rows = table[a : a + _CHUNK]
        g = np.full((len(rows), len(cols), _W), 32, dtype=np.uint8)  # (n, c, 16) left-padded
        k = 0
        for lo, hi in runs:
            g[:, k : k + hi - lo, _W - width :] = rows[:, lo:hi]
            k += hi - lo
        vals = _fields(g)
        if vals is None:
            return None
        k = 0
        for lo, hi in runs:
            out[a : a + _CHUNK, lo:hi] = vals[:, k : k + hi - lo]
            k += hi - lo
    return out


def _runs(cols: list[int]) -> list[tuple[int, int]]:
    """Sorted column indices -> [(start, stop)] of their contiguous runs."""
    runs: list[tuple[int, int]] = []
    for c in cols:
        if runs and runs[-1][1] == c:
            runs[-1] = (runs[-1][0], c + 1)
        else:
            runs.append((c, c + 1))
    return runs


def _fields(g: np.ndarray) -> np.ndarray | None:
    """(n, c) values of (n, c, 16) uint8 right-aligned, space-padded fields, or None."""
    n, ncols = g.shape[:2]
    # few, small temporaries: this loop is memory-bound
    d = g - np.uint8(48)
    dig = d < 10
    dot, ns = g == 46, g != 32
    e = g | np.uint8(32)  # E or e
    e = e == 101
    sign = g == 45
    sign |= g == 43
    # each field one right-aligned token: its set bytes are the run of its length
    nsw = ns.view(np.uint64)  # (n, c, 2)
    lo, hi = nsw[..., 0], nsw[..., 1]
    gaps = ((nsw << np.uint64(8)) & ~nsw).any()  # a set byte followed by a clear one
    if gaps or not ((hi >> np.uint64(56)) == 1).all() or ((lo != 0) & (hi != _ONES)).any():
        return None
    length = _bytesum(nsw)
    dotw, ew = dot.view(np.uint64), e.view(np.uint64)
    n_dig, n_dot = _bytesum(dig.view(np.uint64)), _bytesum(dotw)
    n_e, n_sign = _bytesum(ew), _bytesum(sign.view(np.uint64))
    if n_dot.max() > 1 or n_e.max() > 1 or n_sign.max() > 2:
        return None
    if not np.array_equal(n_dig + n_dot + n_e + n_sign, length):
        return None  # a character that is no digit, dot, E or sign (the classes are disjoint)
    flat = g.reshape(-1)
    base = np.arange(0, flat.size, _W).reshape(n, ncols)  # (n, c) offset of each field
    has_e = n_e == 1
    ecol = np.where(has_e, _position(ew), _W)  # the mantissa ends before column ecol
    dcol = _position(dotw)
    lead = flat[base + _W - length]  # the token's first character
    msign = (lead == 45) | (lead == 43)
    nxt = flat[base + np.minimum(ecol + 1, _W - 1)]
    xsign = has_e & ((nxt == 45) | (nxt == 43))
    mant_digits = ecol - (_W - length) - msign - n_dot
    exp_digits = _W - 1 - ecol - xsign
    if (
        not np.array_equal(n_sign, msign + xsign.astype(np.int64))
        or mant_digits.min() < 1
        or np.any(has_e & ((exp_digits < 1) | (exp_digits > 3)))
        or np.any((n_dot == 1) & (dcol > ecol))
    ):
        return None
    d *= dig
    s = _digits(d)  # (n, c) int64 < 10**16: every digit at its column's weight
    q = np.where(has_e, exp_digits, 0)  # the exponent's digits sit in the q lowest columns
    x = s % _I10[q]
    gap = (s - x) // _I10[_W - ecol]  # the mantissa's digits, the dot's column left in as a 0
    p = np.where(n_dot == 1, ecol - 1 - dcol, 0)  # digits after the dot
    r = gap % _I10[p]
    m = np.where(n_dot == 1, (gap - r) // 10 + r, gap)  # (n, c) the mantissa, an integer
    k = np.where(has_e & (nxt == 45), -x, x) - p
    if m.max() >= 2**53 or np.abs(k).max() > 22:
        return None  # past the fast path's exact range
    m = m.astype(np.float64)  # exact below 2**53
    pk = _P10[np.abs(k)]
    v = np.where(k >= 0, m * pk, m / pk)
    return np.where(lead == 45, -v, v)
