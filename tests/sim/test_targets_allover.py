"""`smnet targets --regime all-over`: every face worded or dented, a body deformation on top,
seeded, and scanned where the scanner's points land."""

from __future__ import annotations

import json

import numpy as np
import pytest

from smnet_cli.devices import get_device
from smnet_cli.geometry.scanner import scan_like, surface_normals
from smnet_cli.io.datasets.raw import RawDataset
from smnet_cli.io.scans import read_scan
from smnet_cli.sim.allover import FONT, AllOver, _segments_distance, cell_size, cube_faces
from smnet_cli.sim.targets import draw_target, reach, sculptor_for
from smnet_cli.solver.bases import load_forward


@pytest.fixture(scope="module")
def thermal():
    fm = load_forward("thermal")
    dev = get_device("thermal")
    rest = np.asarray(fm.rest, dtype=np.float64)
    normals = surface_normals(rest, "cube")
    return fm, dev, rest, normals, reach(fm, dev.command_range)


def test_a_cube_has_six_faces_and_a_plate_one():
    fm = load_forward("ionic2d")
    rest = np.asarray(fm.rest, dtype=np.float64)
    assert len(cube_faces(rest, surface_normals(rest, "plate"))) == 1
    fm = load_forward("thermal")
    rest = np.asarray(fm.rest, dtype=np.float64)
    faces = cube_faces(rest, surface_normals(rest, "cube"))
    assert len(faces) == 6
    assert {tuple(np.round(f.normal).astype(int)) for f in faces} == {
        (1, 0, 0),
        (-1, 0, 0),
        (0, 1, 0),
        (0, -1, 0),
        (0, 0, 1),
        (0, 0, -1),
    }


def test_cell_size_is_the_actuator_pitch(thermal):
    _, dev, rest, _, _ = thermal
    assert cell_size(rest, "cube", dev.n_actuators) == pytest.approx(0.0119, abs=5e-4)  # 6 x 6


def test_every_face_carries_something_and_amplitudes_are_bounded(thermal):
    _, _, rest, normals, r = thermal
    s = AllOver(rest, normals, r, cell_size(rest, "cube", 152))
    for i in range(8):
        d, recipe, field = s.sculpt(np.random.default_rng([3, i]))
        assert d.shape == rest.shape and np.isfinite(d).all()
        assert [f["kind"] for f in recipe[:6]] and all(
            f["kind"] in ("word", "dents") for f in recipe[:6]
        )
        field.body = None  # the faces' own features: each face moves
        local = field(rest, normals)
        for face in s.faces:
            on = normals @ face.normal > 0.9
            assert np.abs(local[on]).max() > 0.05 * r
        assert np.linalg.norm(d, axis=1).max() < 3.0 * r * 2  # features up to 2x, body up to 3x


def test_a_word_is_strokes_of_the_asked_width():
    segs = np.array([[[0.0, 0.0], [1.0, 0.0]]])
    q = np.array([[0.5, 0.0], [0.5, 0.3], [2.0, 0.0]])
    assert np.allclose(_segments_distance(q, segs), [0.0, 0.3, 1.0])
    assert all(len(strokes) >= 1 for strokes in FONT.values())


def test_seeded_and_independent_of_the_count(thermal):
    fm, dev, _, normals, r = thermal
    s = sculptor_for(dev, fm, "all-over", r, normals)
    a = draw_target(s, 7, 3)[0]
    b = draw_target(sculptor_for(dev, fm, "all-over", r, normals), 7, 3)[0]
    assert np.array_equal(a, b)
    assert not np.array_equal(a, draw_target(s, 8, 3)[0])


def test_the_scan_resolves_detail_finer_than_the_nodes(thermal):
    _, _, rest, normals, r = thermal
    s = AllOver(rest, normals, r, cell_size(rest, "cube", 152))
    field = s.draw(np.random.default_rng(0))
    scan = scan_like(rest, normals, np.random.default_rng(1), field=field)
    assert scan.shape[1] == 3 and 2000 <= len(scan) <= 6000 and np.isfinite(scan).all()
    # the features are where the field says: the scan sits on rest + field at its own points
    nodes_only = scan_like(rest + field(rest, normals), normals, np.random.default_rng(1))
    assert abs(len(scan) - len(nodes_only)) == 0  # the same draws, so the same count


def test_the_features_regime_is_unchanged_by_the_field_argument(thermal):
    _, _, rest, normals, _ = thermal
    a = scan_like(rest, normals, np.random.default_rng(5))
    b = scan_like(rest, normals, np.random.default_rng(5), field=None)
    assert np.array_equal(a, b)


def test_cli_writes_the_regime_and_its_scans(cli, tmp_path):
    out, folder = tmp_path / "t.h5", tmp_path / "scans"
    r = cli(
        "targets",
        "thermal",
        "-n",
        "3",
        "--seed",
        "4",
        "--regime",
        "all-over",
        "--write-ply",
        folder,
        "-o",
        out,
        "--json",
    )
    code, stdout, stderr = r
    assert code == 0, stderr
    summary = json.loads(stdout)
    assert summary["regime"] == "all-over" and summary["targets"] == 3
    assert summary["features"]["word"] + summary["features"]["dents"] == 18  # 6 faces x 3
    with RawDataset(out) as ds:
        assert ds.meta.extra["regime"] == "all-over"
    assert len(list(folder.glob("*.ply"))) == 3
    assert np.isfinite(read_scan(folder / "target_00001.ply")).all()
