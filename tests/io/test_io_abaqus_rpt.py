"""The Abaqus field-report reader: layouts, frame choice, regions, and every malformed case."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from smnet_cli.errors import ReadError, SmnetError
from smnet_cli.io.fea import abaqus_inp, abaqus_rpt
from smnet_cli.io.fea.abaqus_rpt import read_buffer
from smnet_cli.io.fea.abaqus_rpt_writer import abaqus_number, format_block


@pytest.fixture
def ing(fixtures):
    return fixtures / "ingest"


def _rest(ing):
    return abaqus_inp.read(ing / "model.inp").rest


def test_one_line_header_crlf_footers_two_instances(ing):
    data = (ing / "trial_001.rpt").read_bytes()
    assert b"\r\n" in data and b"Minimum" in data
    nd = read_buffer(data, "trial_001.rpt")
    assert nd.instances == ["FINGER-1", "BASE-1"] and nd.n_nodes == 32
    assert nd.frame == "step 'Inflate', frame 'Increment 20: Step Time = 1.000'"
    assert np.array_equal(nd.labels[:20], np.arange(1, 21))  # rows were written 20 .. 1
    np.testing.assert_allclose(nd.coord - nd.u, _rest(ing), atol=2e-5)
    assert nd.u[:20].any() and not nd.u[20:].any()


def test_two_line_header_steps_and_frames(ing):
    data = (ing / "abaqus_6x_two_line_u_only.rpt").read_text()
    nd = read_buffer(data)
    assert "Step-2" in nd.frame and "Increment 3" in nd.frame and nd.coord is None
    assert "Increment 10" in read_buffer(data, step="Step-1").frame
    assert "Increment 5" in read_buffer(data, step="1", frame="5").frame
    assert "Increment 0" in read_buffer(data, step="step-1", frame="first").frame
    u5, u10 = read_buffer(data, step="Step-1", frame="5").u, read_buffer(data, step="Step-1").u
    np.testing.assert_allclose(2 * u5, u10, atol=2e-5)
    with pytest.raises(
        ReadError, match=r"no frame '7' in step 'Step-1'; the file has .*Increment 5"
    ):
        read_buffer(data, "x.rpt", step="Step-1", frame="7")
    with pytest.raises(ReadError, match=r"no step 'Step-9'; the file has 'Step-1', 'Step-2'"):
        read_buffer(data, "x.rpt", step="Step-9")


def test_rest_from_frame0(ing):
    nd = read_buffer((ing / "trial_002.rpt").read_bytes(), rest_frame0=True)
    np.testing.assert_allclose(nd.rest, _rest(ing), atol=2e-5)
    with pytest.raises(ReadError, match="frame 0"):
        u_only = (ing / "abaqus_6x_two_line_u_only.rpt").read_text()
        read_buffer(u_only, rest_frame0=True)


def test_regions_are_averaged_or_refused(ing):
    data = (ing / "abaqus_regions_novalue.rpt").read_text()
    nd = read_buffer(data, "r.rpt")
    assert nd.n_nodes == 32 and nd.instances == ["FINGER-1", "BASE-1"]
    assert any("4 nodes appear in several sections for U" in w for w in nd.warnings)
    ref = read_buffer((ing / "trial_001.rpt").read_bytes())
    # node 9: NoValue in Region_2, so Region_1's value alone; nodes 10-12 the mean of both
    assert abs(nd.u[8, 0] - ref.u[8, 0] * 0.5 / 0.5) < 1e-4
    with pytest.raises(ReadError, match=r"r.rpt:\d+: node FINGER-1.9 appears 2 times in U"):
        read_buffer(data, "r.rpt", strict=True)


def test_novalue_without_another_section_is_an_error(ing):
    text = (ing / "abaqus_regions_novalue.rpt").read_text()
    text = text.replace("Region_2", "Region_1")  # same region name: still two sections
    lines = text.split("\n")
    k = next(i for i, ln in enumerate(lines) if ln.split()[:1] == ["7"])
    lines[k] = (
        f"{'7':>16}" + f"{'NoValue':>16}" * 4 + "".join(f"{x:>16}" for x in lines[k].split()[5:])
    )
    with pytest.raises(ReadError, match=rf"x.rpt:{k + 1}: node FINGER-1.7 has no value"):
        read_buffer("\n".join(lines), "x.rpt")


def test_any_row_order_and_variable_widths(ing):
    text = (ing / "trial_003.rpt").read_text().replace("\r\n", "\n")
    ref = read_buffer(text)
    lines = text.split("\n")
    rows = [
        i
        for i, ln in enumerate(lines)
        if ln.split()[:1] and ln.split()[0].isdigit() and len(ln.split()) == 8
    ]
    rng = np.random.default_rng(0)
    shuffled = list(lines)
    block = rows[-32:-12]  # the last frame's FINGER-1 rows
    for i, j in zip(block, rng.permutation(block), strict=True):
        shuffled[i] = " ".join(lines[j].split())  # also no padding: rows of any width
    nd = read_buffer("\n".join(shuffled))
    np.testing.assert_array_equal(nd.labels, ref.labels)
    np.testing.assert_allclose(nd.u, ref.u)


def test_localised_titles_and_no_star_lines(ing):
    text = (ing / "trial_001.rpt").read_text().replace("\r\n", "\n")
    de = (
        text.replace("Field Output reported at nodes for part:", "Feldausgabe an Knoten, Teil:")
        .replace("Step:", "Schritt:")
        .replace("Frame:", "Inkrement:")
        .replace("Field Output Report", "Feldausgabebericht")
    )
    nd = read_buffer(de)
    assert nd.instances == ["FINGER-1", "BASE-1"] and "Increment     20" not in nd.frame
    assert "Inflate" in nd.frame and "Increment 20" in nd.frame
    bare = "\n".join(ln for ln in de.split("\n") if not ln.startswith("****"))
    assert "Increment 20" in read_buffer(bare).frame  # one block, the meta of the first table


def test_wrapped_wide_table():
    lab = np.array([3, 1, 2])
    u = np.arange(9.0).reshape(3, 3) / 10
    head = (
        "Field Output reported at nodes for part: PART-1-1\n\n"
        "            Node            U.U1            U.U2\n"
        "           Label          @Loc 1          @Loc 1\n"
        "------------------------------------------------\n"
        "            U.U3\n          @Loc 1\n----------------\n"
    )
    rows = "".join(
        f"{a:16d}{b:16.5f}{c:16.5f}\n{d:16.5f}\n" for a, (b, c, d) in zip(lab, u, strict=True)
    )
    nd = read_buffer(head + rows + "\n")
    np.testing.assert_array_equal(nd.labels, [1, 2, 3])
    np.testing.assert_allclose(nd.u, u[np.argsort(lab)])
    with pytest.raises(ReadError, match=r":14: expected the rest of a wrapped row"):
        read_buffer(head + rows.rsplit("\n", 2)[0] + "\n")


def test_u_only_and_coord_only_tables():
    lab = np.arange(1, 4)
    pts = np.eye(3)
    only_c = read_buffer(format_block([("A", lab, None, pts)]))
    assert only_c.u is None and np.allclose(only_c.coord, pts)
    only_u = read_buffer(format_block([("A", lab, pts, None)], two_line=True, footer=False))
    assert only_u.coord is None and np.allclose(only_u.u, pts)


def test_2d_model_gets_z_zero():
    text = (
        "Field Output reported at nodes for part: PLATE-1\n\n"
        "      Node Label            U.U1            U.U2\n"
        "                          @Loc 1          @Loc 1\n"
        "------------------------------------------------\n"
        "               1     1.47058E-03    -2.54712E-03\n"
        "               2    -46.3233E-12         -5.E-33\n"
    )
    nd = read_buffer(text)
    np.testing.assert_allclose(nd.u, [[1.47058e-3, -2.54712e-3, 0], [-46.3233e-12, -5e-33, 0]])


def test_length_unit_scales():
    nd = read_buffer(format_block([("A", np.array([1]), np.ones((1, 3)), None)]), length_unit="mm")
    np.testing.assert_allclose(nd.u, 1e-3)
    assert nd.unit == "--length-unit mm"


def _edit_row(text: str, label: int, fn) -> str:
    """Apply fn to the tokens of FINGER-1's row `label` in the last frame."""
    lines = text.split("\n")
    k = [i for i, ln in enumerate(lines) if ln.split()[:1] == [str(label)] and len(ln.split()) == 8]
    k = k[-2]  # the last frame: FINGER-1's row comes before BASE-1's
    lines[k] = "".join(t.rjust(16) for t in fn(lines[k].split()))
    return "\n".join(lines)


@pytest.mark.parametrize(
    "edit,message",
    [
        (lambda t: t[: len(t) * 2 // 3 - 40], r"the last row is cut short .* truncated"),
        (lambda t: _edit_row(t, 4, lambda r: r[:-1]), r":\d+: expected 8 values"),
        (lambda t: _edit_row(t, 4, lambda r: r + ["1."]), r":\d+: expected 8 values"),
        (
            lambda t: _edit_row(t, 5, lambda r: r[:2] + ["9.948O8"] + r[3:]),
            r"expected a number, found '9.948O8'",
        ),
        (lambda t: _edit_row(t, 5, lambda r: ["5.5"] + r[1:]), r"expected an integer node label"),
        (lambda t: t.replace("Node Label", "Element Label"), "expected nodal output"),
        (
            lambda t: re.sub(r"^-{100,}\n", "", t, flags=re.M),
            "expected a column header and a dash line before data rows",
        ),
        (
            lambda t: t.replace(
                "Field Output reported at nodes for part: FINGER-1", "Something", 1
            ),
            "expected a section title",
        ),
        (lambda t: re.sub(r"\b(U\.U|COORD\.COOR)(\d)", r"S.S\2", t), "expected U .* or COORD"),
        (lambda t: "nothing to see here\n", "expected an Abaqus field report"),
    ],
)
def test_malformed(ing, edit, message):
    text = (ing / "trial_002.rpt").read_text().replace("\r\n", "\n")
    with pytest.raises(ReadError, match=message):
        read_buffer(edit(text), "t.rpt")


def test_error_names_the_line(ing):
    text = (ing / "trial_002.rpt").read_text().replace("\r\n", "\n")
    lines = text.split("\n")
    k = max(i for i, ln in enumerate(lines) if ln.split()[:1] == ["4"])
    lines[k] = lines[k][:-16]
    with pytest.raises(ReadError, match=rf"^t.rpt:{k + 1}: expected 8 values"):
        read_buffer("\n".join(lines), "t.rpt")


@pytest.mark.parametrize(
    "data,message",
    [
        (b"", "empty"),
        (b"  \r\n\n", "empty"),
        (bytes(range(256)) * 4, "binary"),
        (b"\x89HDF\r\n\x1a\n" + b"\x00" * 64, "binary"),
    ],
)
def test_empty_and_binary(data, message):
    with pytest.raises(ReadError, match=message):
        read_buffer(data, "t.rpt")


def test_abaqus_number_style():
    for x, s in [
        (0, "0."),
        (-50, "-50."),
        (0.903152, "903.152E-03"),
        (1093.75, "1.09375E+03"),
        (-5e-33, "-5.E-33"),
        (9.94808, "9.94808"),
    ]:
        assert abaqus_number(x) == s
        assert float(s) == pytest.approx(x, rel=1e-6)


def test_abaqus_2025_report_of_two_instances(ing):
    """A report as Abaqus 2025 writes it (fixtures/ingest/README.md says where it came from)."""
    nd = abaqus_rpt.read(ing / "abaqus_2025_two_instances_U_COORD.rpt")
    assert nd.instances == ["FINGER-1", "BASE-1"] and nd.n_nodes == 32


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_random_corruption_raises_only_our_errors(ing, data):
    """Whatever happens to a valid report, the reader returns or raises a SmnetError."""
    raw = bytearray((ing / "trial_001.rpt").read_bytes())
    for _ in range(data.draw(st.integers(1, 4))):
        op = data.draw(st.sampled_from(["flip", "cut", "insert", "truncate", "dup"]))
        i = data.draw(st.integers(0, len(raw) - 1))
        if op == "flip":
            raw[i] = data.draw(st.integers(0, 255))
        elif op == "cut":
            del raw[i : i + data.draw(st.integers(1, 400))]
        elif op == "insert":
            raw[i:i] = data.draw(st.binary(min_size=1, max_size=20))
        elif op == "truncate":
            del raw[i:]
        else:
            raw[i:i] = raw[i : i + data.draw(st.integers(1, 300))]
        if not raw:
            break
    try:
        read_buffer(bytes(raw), "fuzz.rpt", rest_frame0=data.draw(st.booleans()))
    except SmnetError:
        pass


def test_manual_style_without_blank_lines():
    """As the Abaqus manuals print reports: no blank lines, nothing indented, no star line."""
    text = (
        "Field Output Report\nSource 1\n---------\nODB: SkewPlate.odb\nStep: Apply pressure\n"
        "Frame: Increment      1: Step Time =    1.000\nLoc 1 : Nodal values from source 1\n"
        'Output sorted by column "Node Label".\nField Output reported at nodes for part: PLATE-1\n'
        "Node            U.U1            U.U2            U.U3\n"
        "Label          @Loc 1          @Loc 1          @Loc 1\n" + "-" * 65 + "\n"
        "7    -2.57405E-03    -759.298E-06    -48.5985E-03\n"
        "1    -2.68697E-03    -747.394E-06    -49.4696E-03\n"
    )
    nd = read_buffer(text)
    assert nd.frame == "step 'Apply pressure', frame 'Increment 1: Step Time = 1.000'"
    assert nd.instances == ["PLATE-1"] and nd.labels.tolist() == [1, 7]
    np.testing.assert_allclose(nd.u[0], [-2.68697e-3, -747.394e-6, -49.4696e-3])


def test_a_stated_length_unit_is_read_and_wins():
    """smnet's own reports say `Length unit:` under the Frame line (Abaqus says none)."""
    labels, u = np.arange(1, 4), np.full((3, 3), 2.0)
    text = format_block([("P-1", labels, u, u + 10.0)], unit="mm")
    nd = read_buffer(text, "t.rpt")
    assert nd.unit == "file: mm" and np.allclose(nd.u, 2e-3) and np.allclose(nd.coord, 12e-3)
    nd = read_buffer(text, "t.rpt", length_unit="m")
    assert np.allclose(nd.u, 2e-3) and any("ignored" in w for w in nd.warnings)
    assert read_buffer(format_block([("P-1", labels, u, u)]), "t.rpt").unit == "m (assumed)"
    with pytest.raises(ReadError, match="unknown length unit 'furlong'"):
        read_buffer(text.replace("Length unit: mm", "Length unit: furlong"), "t.rpt")
