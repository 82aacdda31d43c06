"""Figures: the per-actuator map on each built-in layout, the 30x30 point map, the bar chart."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.evaluation import plots


def _cube_surface(n=12, half=0.03):
    g = np.linspace(-half, half, n)
    a, b = (x.ravel() for x in np.meshgrid(g, g))
    out = []
    for ax in range(3):
        o = [i for i in range(3) if i != ax]
        for s in (-half, half):
            p = np.zeros((a.size, 3))
            p[:, o[0]], p[:, o[1]], p[:, ax] = a, b, s
            out.append(p)
    return np.unique(np.concatenate(out), axis=0)


@pytest.mark.parametrize("name", ["thermal", "ionic3d", "ionic2d"])
def test_actuator_map_on_builtin_layouts(name, tmp_path):
    from smnet_cli.devices import get_device

    spec = get_device(name).to_dict()
    err = np.linspace(0, 1, len(spec["actuators"]))
    out = plots.actuator_error_map(err, spec, tmp_path / "map.png")
    assert out.stat().st_size > 1000 and out.read_bytes()[:4] == b"\x89PNG"


def test_voxel_faces_show_every_surface_cell():
    from smnet_cli.devices import get_device

    spec = get_device("thermal").to_dict()
    faces = plots._actuator_faces(spec)
    assert all(len(v) == 36 for v in faces.values())  # 6x6 cells on each face
    seen = np.concatenate(list(faces.values()))
    assert set(seen) == set(range(152))  # edge cells appear on several faces
    ijk = np.array([a["ijk"] for a in spec["actuators"]])
    assert all(ijk[i, 0] == 5 for i in faces["+x"]) and all(ijk[i, 2] == 0 for i in faces["-z"])


def test_unknown_layout_falls_back_to_bars(tmp_path):
    out = plots.actuator_error_map(np.ones(5), None, tmp_path / "bars.png")
    assert out.is_file()


def test_face_cells_average_each_cell():
    pts = _cube_surface()
    err = pts[:, 0] + 0.03  # grows along +x
    cells = plots.face_cells(pts, err, "+x", cells=6)
    assert np.allclose(cells, 0.06)  # the +x face is at x = 0.03 everywhere
    cells = plots.face_cells(pts, err, "-y", cells=6)  # h = x on the -y face: columns grow
    assert np.all(np.diff(cells, axis=1) > 0) and np.allclose(np.diff(cells, axis=0), 0)
    cells = plots.face_cells(pts, err, "+y", cells=6)  # h = -x on the back face
    assert np.all(np.diff(cells, axis=1) < 0)


def test_point_map_and_compare_bars(tmp_path):
    pts = _cube_surface()
    out = plots.point_error_map(pts, np.abs(pts[:, 2]), {"kind": "cube"}, tmp_path / "p.png")
    assert out.is_file()
    out = plots.point_error_map(pts[:, :], np.ones(len(pts)), {"kind": "plate"}, tmp_path / "q.png")
    assert out.is_file()
    rows = [
        {"label": "a/exp", "r2_mean": 0.9, "r2_std": 0.01},
        {"label": "b/exp", "r2_mean": 0.5, "r2_std": None},
    ]
    assert plots.compare_bars(rows, tmp_path / "bars.png").is_file()
    with pytest.raises(Exception, match="exists"):
        plots.compare_bars(rows, tmp_path / "bars.png")  # never clobbers without force
