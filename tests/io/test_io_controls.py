"""The commands table: header or not, id columns, separators, matching to trial files."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.errors import InputError, ReadError, UsageError
from smnet_cli.io.commands.controls import command_problems, match_rows, read_controls


def _table(tmp_path, text, name="c.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


FILES = ["out/trial_1.rpt", "out/trial_2.rpt", "out/trial_10.rpt"]


def test_no_header_by_order(tmp_path):
    ctl = read_controls(_table(tmp_path, "0.1,0.2\n0.3,0.4\n0.5,0.6\n"))
    assert ctl.ids is None and ctl.names is None and ctl.width == 2
    rows, how = match_rows(ctl, FILES)
    assert rows.tolist() == [0, 1, 2] and how.startswith("by order")


def test_header_with_id_column_anywhere(tmp_path):
    ctl = read_controls(_table(tmp_path, "a0,Trial,a1\n1,trial_10,2\n3,trial_1,4\n5,trial_2,6\n"))
    assert ctl.id_column == "Trial" and ctl.names == ["a0", "a1"]
    rows, how = match_rows(ctl, FILES)
    np.testing.assert_array_equal(ctl.values[rows], [[3, 4], [5, 6], [1, 2]])
    assert "id column" in how


def test_integer_ids_match_numbers_in_file_names(tmp_path):
    ctl = read_controls(_table(tmp_path, "trial,a\n10,0.3\n1,0.1\n2,0.2\n"))
    rows, _ = match_rows(ctl, FILES)
    np.testing.assert_allclose(ctl.values[rows, 0], [0.1, 0.2, 0.3])
    rows, _ = match_rows(ctl, FILES, r"trial_(\d+)")
    np.testing.assert_allclose(ctl.values[rows, 0], [0.1, 0.2, 0.3])
    rows, _ = match_rows(ctl, ["trial_7.rpt"])
    assert rows.tolist() == [-1]


def test_pandas_index_and_text_ids_without_header(tmp_path):
    ctl = read_controls(_table(tmp_path, ",a0,a1\n0,1,2\n1,3,4\n"))
    assert ctl.id_column == "" and ctl.width == 2
    ctl = read_controls(_table(tmp_path, "trial_1 0.5 0.6\ntrial_2 0.7 0.8\n"))
    assert ctl.ids == ["trial_1", "trial_2"] and ctl.width == 2


def test_row_number_column_told_apart_by_the_device_width(tmp_path):
    p = _table(tmp_path, "1,0.5,0.6\n2,0.7,0.8\n3,0.1,0.2\n")
    assert read_controls(p).width == 3
    ctl = read_controls(p, n_actuators=2)
    assert ctl.width == 2 and ctl.ids == ["1", "2", "3"] and "row numbers" in ctl.note


def test_semicolons_and_decimal_commas(tmp_path):
    ctl = read_controls(_table(tmp_path, "# commands from the sweep\na;b\n0,5;-0,25\n1;0\n"))
    np.testing.assert_allclose(ctl.values, [[0.5, -0.25], [1, 0]])
    assert ctl.lines.tolist() == [3, 4]


def test_match_by_row_number(tmp_path):
    ctl = read_controls(_table(tmp_path, "0.1\n0.2\n0.3\n0.4\n"))
    rows, how = match_rows(ctl, ["r_0.rpt", "r_3.rpt"], r"r_(\d+)")
    assert rows.tolist() == [0, 3] and "0-based" in how
    rows, how = match_rows(ctl, ["r_1.rpt", "r_4.rpt", "r_5.rpt"], r"r_(\d+)")
    assert rows.tolist() == [0, 3, -1] and "1-based" in how
    with pytest.raises(UsageError, match="not a row number"):
        match_rows(ctl, ["r_a.rpt"], r"r_(\w)")
    with pytest.raises(InputError, match="does not match"):
        match_rows(ctl, ["x.rpt"], r"r_(\d+)")
    with pytest.raises(UsageError, match="not a regular expression"):
        match_rows(ctl, ["x.rpt"], r"r_(\d+")


def test_command_problems():
    v = np.array([[0.5, -1.0], [np.nan, 0], [0.2, 1.5]])
    out = command_problems(v, (-1, 1), "thermal", "c.csv", np.array([2, 3, 4]))
    assert out[0] is None and "c.csv:3: NaN" in out[1]
    assert "c.csv:4: command 1.5 (column 2) is outside the range [-1, 1] of thermal" == out[2]


@pytest.mark.parametrize(
    "text,message",
    [
        ("", "empty"),
        ("a,b\n", "no command rows after the header"),
        ("0.1,0.2\n0.3\n", r"c.csv:2: expected 2 columns, found 1"),
        ("a,b\n0.1,x\n", r"c.csv:2: expected a number in column b, found 'x'"),
        ("a,a\n0.1,0.2\n", "column 'a' appears twice"),
        ("trial,a\nt1,0.1\nt1,0.2\n", None),
        ("trial,name,a\nt1,x,0.1\n", "several columns look like trial ids"),
    ],
)
def test_malformed(tmp_path, text, message):
    p = _table(tmp_path, text)
    if message is None:  # duplicated ids are found when matching
        with pytest.raises(ReadError, match=r"c.csv:3: trial id 't1' appears twice"):
            match_rows(read_controls(p), ["t1.rpt"])
        return
    with pytest.raises(InputError, match=message):
        read_controls(p)
