"""The Abaqus input-file reader: parts, instance translation and rotation, includes, errors."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.errors import ReadError
from smnet_cli.io.fea.abaqus_inp import read, read_buffer, rotation_matrix


def test_fixture_model(fixtures):
    nd = read(fixtures / "ingest" / "model.inp")
    assert nd.instances == ["FINGER-1", "BASE-1"] and nd.n_nodes == 32
    # Finger node 2 sits at part-local (5, 0, 0): translated by (10, 0, 0) to (15, 0, 0), then
    # turned 90 degrees about the z axis through (10, 0, 0): (10, 5, 0).
    np.testing.assert_allclose(nd.rest[1], [10, 5, 0], atol=1e-12)
    np.testing.assert_allclose(nd.rest[20:], read(fixtures / "ingest" / "model.inp").rest[20:])
    assert nd.rest[20:].min() == -3  # Base-1 has no transform


def test_rotation_convention():
    r = rotation_matrix(np.array([0.0, 0.0, 2.0]), 90)
    np.testing.assert_allclose(r @ [1, 0, 0], [0, 1, 0], atol=1e-12)  # right-handed about +z
    text = """*Part, name=P
*Node
1, 1., 0., 0.
2, 0., 0., 1.
*End Part
*Assembly, name=A
*Instance, name=I, part=P
0., 0., 0.
0., 0., 0., 1., 0., 0., 90.
*End Instance
*End Assembly
"""
    nd = read_buffer(text)
    # rotating about +x by 90 degrees takes +z to -y
    np.testing.assert_allclose(nd.rest, [[1, 0, 0], [0, -1, 0]], atol=1e-12)


def test_translation_then_rotation():
    text = """*Part, name=P
*Node
 1, 1.0, 0.0
*End Part
*Assembly, name=A
*Instance, name=I, part=P
 1.0, 0.0, 0.0
 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 180.0
*End Instance
*End Assembly
"""
    # translate to (2, 0, 0), then half a turn about z through the origin: (-2, 0, 0)
    np.testing.assert_allclose(read_buffer(text).rest, [[-2, 0, 0]], atol=1e-12)


def test_flat_file_include_and_units(tmp_path):
    (tmp_path / "mesh.inp").write_text("*Node, nset=ALL\n1, 0, 0, 0\n2, 10, 0, 0\n")
    (tmp_path / "job.inp").write_text(
        "*Heading\n** a flat input file\n*Include, input=mesh.inp\n*Element, type=T3D2\n1, 1, 2\n"
    )
    nd = read(tmp_path / "job.inp", length_unit="mm")
    assert nd.instances == ["PART-1-1"]
    np.testing.assert_allclose(nd.rest, [[0, 0, 0], [0.01, 0, 0]])


@pytest.mark.parametrize(
    "text,message",
    [
        ("*Heading\n*Element\n1, 1, 2\n", "expected \\*Node definitions"),
        ("*Node\n1, 0, zero, 0\n", ":2: expected numbers"),
        ("*Node\n1, 0\n", ":2: expected label, x, y"),
        ("*Assembly\n*Instance, name=I, part=Q\n*End Instance\n", "part 'Q', which is not defined"),
        (
            "*Part, name=P\n*Node\n1,0,0,0\n*End Part\n*Instance, name=I, part=P\n1, 2\n",
            "expected a translation",
        ),
        ("*Node, system=C\n1, 1, 0, 0\n", "only rectangular"),
    ],
)
def test_malformed(text, message):
    with pytest.raises(ReadError, match=message):
        read_buffer(text, "m.inp")
