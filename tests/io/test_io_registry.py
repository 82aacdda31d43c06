"""Reader registry, text decoding, length units, rest files; fuzzing the table readers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from smnet_cli.errors import InputError, ReadError, SmnetError, UsageError
from smnet_cli.io.commands.controls import read_controls
from smnet_cli.io.fea.abaqus_inp import read_buffer as read_inp
from smnet_cli.io.fea.registry import pick_reader, read_rest
from smnet_cli.io.fea.units import length_factor
from smnet_cli.io.text import decode_text


def test_units():
    assert length_factor("mm") == 1e-3 and length_factor(" M ") == 1 and length_factor("µm") == 1e-6
    with pytest.raises(UsageError, match="unknown length unit 'parsec'"):
        length_factor("parsec")
    with pytest.raises(InputError, match="f.txt:3: unknown length unit"):
        length_factor("parsec", "f.txt", 3)


def test_decode_text():
    assert decode_text("\ufeffabc".encode(), "f") == "abc"
    assert decode_text("ODB: C:/Users/José/a.odb".encode("latin-1"), "f").endswith("José/a.odb")
    with pytest.raises(ReadError, match="NUL byte at offset 3"):
        decode_text(b"abc\x00def", "f")


def test_pick_reader_by_extension_family_and_force(fixtures):
    rpt = fixtures / "ingest" / "trial_001.rpt"
    head = rpt.read_text()[:4096]
    assert pick_reader(rpt, head).name == "abaqus-rpt"
    assert pick_reader("x.dat", head, family="abaqus").name == "abaqus-rpt"
    assert pick_reader("x.rpt", head, forced="comsol-csv").name == "comsol-csv"
    with pytest.raises(UsageError, match="unknown format"):
        pick_reader("x.rpt", head, forced="ansys")
    with pytest.raises(InputError, match="no reader for extension '.odb'"):
        pick_reader("x.odb", head)
    with pytest.raises(ReadError, match="not recognised"):
        pick_reader("x.txt", "hello world\n")


def test_read_rest_dispatch(fixtures, tmp_path):
    ing = fixtures / "ingest"
    inp = read_rest(ing / "model.inp")
    rpt = read_rest(ing / "trial_001.rpt")
    np.testing.assert_allclose(rpt.rest, inp.rest, atol=2e-5)
    assert read_rest(ing / "comsol_5x_sectionwise_2d.txt").n_nodes == 6
    assert read_rest(ing / "rest_points.csv", "mm").rest.max() == pytest.approx(0.02)


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_random_corruption_of_tables_raises_only_our_errors(fixtures, tmp_path, data):
    name = data.draw(
        st.sampled_from(["inputs_ids.csv", "inputs_order.csv", "model.inp", "rest_points.csv"])
    )
    raw = bytearray((fixtures / "ingest" / name).read_bytes())
    for _ in range(data.draw(st.integers(1, 3))):
        i = data.draw(st.integers(0, max(len(raw) - 1, 0)))
        if data.draw(st.booleans()) and raw:
            raw[i] = data.draw(st.integers(0, 255))
        else:
            raw[i:i] = data.draw(st.binary(min_size=1, max_size=8))
    p = tmp_path / name
    p.write_bytes(bytes(raw))
    try:
        if name.endswith(".inp"):
            read_inp(bytes(raw), p)
        elif name.startswith("inputs"):
            read_controls(p, data.draw(st.sampled_from([None, 2])))
        else:
            read_rest(p)
    except SmnetError:
        pass
