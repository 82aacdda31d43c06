"""The COMSOL readers: spreadsheet, CSV (comma, semicolon), sectionwise; units; solutions."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from smnet_cli.errors import ReadError, SmnetError
from smnet_cli.io.fea import comsol
from smnet_cli.io.fea.registry import pick_reader


@pytest.fixture
def ing(fixtures):
    return fixtures / "ingest"


def test_spreadsheet_units_solutions_duplicates(ing):
    nd = comsol.read(ing / "comsol_6x_spreadsheet_mm_m.txt")
    assert nd.frame == "solution t=1" and nd.unit == "file: mm"
    assert nd.n_nodes == 20 and any("1 duplicated points merged" in w for w in nd.warnings)
    assert nd.rest.max() == pytest.approx(0.020)  # mm coordinates -> m
    assert np.abs(nd.u).max() == pytest.approx(5e-4)  # m displacements stay m
    half = comsol.read(ing / "comsol_6x_spreadsheet_mm_m.txt", solution="t=0.5")
    np.testing.assert_allclose(2 * half.u, nd.u)
    assert comsol.read(ing / "comsol_6x_spreadsheet_mm_m.txt", solution="0.5").frame == half.frame
    assert comsol.read(ing / "comsol_6x_spreadsheet_mm_m.txt", solution="first").frame == half.frame
    with pytest.raises(ReadError, match="no solution 't=3'; the file has t=0.5, t=1"):
        comsol.read(ing / "comsol_6x_spreadsheet_mm_m.txt", solution="t=3")
    with pytest.raises(ReadError, match="appears 2 times"):
        comsol.read(ing / "comsol_6x_spreadsheet_mm_m.txt", strict=True)


def test_csv_variants_agree(ing):
    a = comsol.read(ing / "comsol_csv_comma.csv")
    b = comsol.read(ing / "comsol_csv_semicolon.csv")  # ';' with decimal commas
    assert a.frame == b.frame == "solution p=2,q=2"  # the tag's comma split the name: merged
    np.testing.assert_allclose(a.u, b.u)
    np.testing.assert_allclose(a.rest, b.rest)
    assert np.abs(a.u).max() == pytest.approx(5e-4)  # (mm) columns -> m
    first = comsol.read(ing / "comsol_csv_comma.csv", solution="p=1,q=2")
    np.testing.assert_allclose(2 * first.u, a.u)


def test_sectionwise_2d(ing):
    nd = comsol.read(ing / "comsol_5x_sectionwise_2d.txt")
    assert nd.n_nodes == 6 and nd.frame == "the only solution"
    np.testing.assert_allclose(nd.rest[:, 2], 0)
    np.testing.assert_allclose(nd.u[4], [0.002, -0.001, 0])
    np.testing.assert_allclose(nd.rest[2], [0.02, 0, 0])


def test_registry_sniffs_the_variant(ing):
    for name, reader in [
        ("comsol_6x_spreadsheet_mm_m.txt", "comsol-spreadsheet"),
        ("comsol_5x_sectionwise_2d.txt", "comsol-sectionwise"),
        ("comsol_csv_comma.csv", "comsol-csv"),
        ("trial_001.rpt", "abaqus-rpt"),
    ]:
        head = (ing / name).read_text()[:4096]
        assert pick_reader(ing / name, head).name == reader
        if name.endswith(".txt"):
            assert pick_reader(ing / name, head, family="comsol").name == reader


def _spreadsheet(ing) -> str:
    return (ing / "comsol_6x_spreadsheet_mm_m.txt").read_text()


@pytest.mark.parametrize(
    "edit,message",
    [
        (lambda t: t.rsplit("\n", 4)[0] + "\n", "the header says 21 nodes, found 18 rows"),
        (lambda t: t.replace("2.5E-06", "NaN", 1), None),  # NaN in an unused solution: fine
        (lambda t: _cell(t, 11, 7, "NaN"), "c.txt:11: NaN, infinite or absurd .* at point 2"),
        (lambda t: t.replace("2.5E-06", "1.2E-6-3.0E-7i", 1), "complex"),
        (
            lambda t: t.replace("2.5E-06                  ", "", 1),
            r":11: expected 9 values, found 8",
        ),
        (lambda t: t.replace("u (m)", "u (kg)"), "not a length unit"),
        (
            lambda t: t.replace("Length unit:        mm", "Length unit:        furlong"),
            "unknown length unit",
        ),
        (
            lambda t: (
                t.replace("u (m)", "T (K)").replace("v (m)", "p (Pa)").replace("w (m)", "q (1)")
            ),
            "expected displacement columns u, v",
        ),
        (
            lambda t: "\n".join(ln for ln in t.split("\n") if ln.startswith("%")),
            "expected data rows",
        ),
    ],
)
def test_malformed_spreadsheet(ing, edit, message):
    if message is None:
        comsol.read_spreadsheet(edit(_spreadsheet(ing)), "c.txt")
        return
    with pytest.raises(ReadError, match=message):
        comsol.read_spreadsheet(edit(_spreadsheet(ing)), "c.txt")


def _cell(text: str, line: int, col: int, value: str) -> str:
    lines = text.split("\n")
    toks = lines[line - 1].split()
    toks[col] = value
    lines[line - 1] = "   ".join(toks)
    return "\n".join(lines)


def test_malformed_csv_and_sectionwise(ing):
    text = (ing / "comsol_csv_comma.csv").read_text()
    with pytest.raises(ReadError, match="expected 9 values, found 8"):
        comsol.read_csv(text.replace(",0,0,", ",0,", 1), "c.csv")
    semi = (ing / "comsol_csv_semicolon.csv").read_text()
    with pytest.raises(ReadError, match="ambiguous decimal separator"):
        comsol.read_csv(semi.replace("0,5", "0.5", 1), "c.csv")
    sec = (ing / "comsol_5x_sectionwise_2d.txt").read_text()
    with pytest.raises(ReadError, match="expected 6 values"):
        comsol.read_sectionwise(sec.rsplit("\n", 2)[0] + "\n", "s.txt")


@pytest.mark.parametrize("field", ["Nodes", "Dimension"])
def test_a_non_ascii_digit_in_a_header_count_is_no_crash(ing, field):
    """'²' is a digit to str.isdigit() but not to int(): a corrupt count (found by the fuzz test
    below) is read as no count, never a ValueError."""
    sec = (ing / "comsol_5x_sectionwise_2d.txt").read_text()
    bad = re.sub(rf"(% {field}:\s+)(\d)", r"\1²\2", sec, count=1)
    assert bad != sec
    try:
        comsol.read_sectionwise(bad.encode(), "s.txt")
    except SmnetError:
        pass


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_random_corruption_raises_only_our_errors(ing, data):
    name = data.draw(
        st.sampled_from(
            [
                "comsol_6x_spreadsheet_mm_m.txt",
                "comsol_csv_semicolon.csv",
                "comsol_5x_sectionwise_2d.txt",
            ]
        )
    )
    raw = bytearray((ing / name).read_bytes())
    for _ in range(data.draw(st.integers(1, 3))):
        i = data.draw(st.integers(0, len(raw) - 1))
        if data.draw(st.booleans()):
            raw[i] = data.draw(st.integers(0, 255))
        else:
            del raw[i : i + data.draw(st.integers(1, 200))]
        if not raw:
            break
    reader = {"txt": comsol.read_spreadsheet, "csv": comsol.read_csv}[name[-3:]]
    if "sectionwise" in name:
        reader = comsol.read_sectionwise
    try:
        reader(bytes(raw), "fuzz", solution=data.draw(st.sampled_from([None, "first", "1"])))
    except SmnetError:
        pass
