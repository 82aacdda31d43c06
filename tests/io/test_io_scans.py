"""Every scan format gives the same cloud; degenerate input gets a clear error."""

from __future__ import annotations

import io

import numpy as np
import pytest

from smnet_cli.errors import InputError, MissingDependencyError, UsageError
from smnet_cli.io.scans import detect_format, read_buffer, read_scan, validate_cloud, write_ply

from helpers.paths import FIXTURES

SCAN = FIXTURES / "scans" / "demo1_thermal.ply"


@pytest.fixture(scope="module")
def cloud() -> np.ndarray:
    return read_scan(SCAN)


def test_real_open3d_ply_is_read(cloud):
    assert cloud.shape == (5048, 3) and cloud.dtype == np.float64
    assert np.isfinite(cloud).all() and np.ptp(cloud, axis=0).min() > 1.0


def _ply_header(fmt, n, typ="double"):
    props = "".join(f"property {typ} {a}\n" for a in "xyz")
    return f"ply\nformat {fmt} 1.0\nelement vertex {n}\n{props}end_header\n".encode()


def test_every_point_format_gives_the_same_cloud(cloud, tmp_path):
    p = cloud[:300]

    def rows(sep):
        return "".join(sep.join(repr(float(v)) for v in r) + "\n" for r in p)

    files = {
        "le.ply": _ply_header("binary_little_endian", 300) + p.astype("<f8").tobytes(),
        "be.ply": _ply_header("binary_big_endian", 300) + p.astype(">f8").tobytes(),
        "ascii.ply": _ply_header("ascii", 300) + rows(" ").encode(),
        "pts.xyz": rows(" ").encode(),
        "pts.txt": ("# a comment\n" + rows("\t")).encode(),
        "pts.csv": ("x,y,z\n" + rows(",")).encode(),
    }
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    np.save(tmp_path / "pts.npy", p)
    write_ply(tmp_path / "written.ply", p, colors=np.zeros((300, 3)))
    for f in [*files, "pts.npy", "written.ply"]:
        np.testing.assert_array_equal(read_scan(tmp_path / f), p, err_msg=f)


def test_float_ply_and_extra_properties(tmp_path):
    p = np.random.default_rng(0).normal(size=(50, 3)).astype(np.float32)
    hdr = (
        b"ply\nformat binary_little_endian 1.0\ncomment x\nelement vertex 50\n"
        b"property float x\nproperty float y\nproperty float z\nproperty uchar red\n"
        b"element camera 0\nproperty float k\nend_header\n"
    )
    rec = np.zeros(50, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1")])
    for j, a in enumerate("xyz"):
        rec[a] = p[:, j]
    (tmp_path / "f.ply").write_bytes(hdr + rec.tobytes())
    np.testing.assert_array_equal(read_scan(tmp_path / "f.ply"), p.astype(np.float64))


def test_meshes_are_sampled_on_their_surface_the_same_in_every_format(tmp_path):
    import trimesh

    box = trimesh.creation.box((2.0, 2.0, 2.0))
    clouds = {}
    for ext in ("obj", "stl", "off", "glb", "ply"):
        data = box.export(file_type=ext)
        (tmp_path / f"box.{ext}").write_bytes(data.encode() if isinstance(data, str) else data)
        clouds[ext] = read_scan(tmp_path / f"box.{ext}", mesh_points=400, seed=1)
    for ext, c in clouds.items():
        assert c.shape == (400, 3)
        np.testing.assert_allclose(np.abs(c).max(axis=1), 1.0, atol=1e-9, err_msg=ext)
        np.testing.assert_allclose(c, clouds["obj"], atol=1e-9, err_msg=ext)
    again = read_scan(tmp_path / "box.obj", mesh_points=400, seed=1)
    np.testing.assert_array_equal(again, clouds["obj"])


def test_stdin_needs_format_and_reads_a_buffer(cloud):
    with pytest.raises(UsageError):
        detect_format("-")
    data = io.BytesIO(_npy_bytes(cloud[:10]))
    np.testing.assert_array_equal(read_buffer(data, "npy"), cloud[:10])


def _npy_bytes(a):
    b = io.BytesIO()
    np.save(b, a)
    return b.getvalue()


@pytest.mark.parametrize(
    "content, message",
    [
        (b"1 2\n3 4\n5 6\n7 8\n", "expected 3 coordinates"),
        (b"1 2 3\n1 2 3\n1 2 3\n1 2 3\n", "all points are equal"),
        (b"1 2 3\n4 5 6\n", "at least 4"),
        (b"1 2 3\nnan 2 3\n4 5 6\n7 8 9\n", "NaN"),
        (b"x y z\n1 2 3\nfoo bar baz\n", "expected numbers"),
    ],
)
def test_degenerate_text_input_names_the_file(tmp_path, content, message):
    f = tmp_path / "bad.xyz"
    f.write_bytes(content)
    with pytest.raises(InputError, match=message) as e:
        read_scan(f)
    assert "bad.xyz" in str(e.value)


def test_degenerate_npy_and_ply(tmp_path):
    np.save(tmp_path / "flat.npy", np.zeros((10, 2)))
    with pytest.raises(InputError, match="shape"):
        read_scan(tmp_path / "flat.npy")
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object))
    with pytest.raises(InputError, match="npy"):
        read_scan(tmp_path / "obj.npy")
    (tmp_path / "short.ply").write_bytes(_ply_header("binary_little_endian", 100) + b"\0" * 24)
    with pytest.raises(InputError, match="ends early"):
        read_scan(tmp_path / "short.ply")
    (tmp_path / "junk.ply").write_bytes(b"not a ply")
    with pytest.raises(InputError, match="not a PLY"):
        read_scan(tmp_path / "junk.ply")
    with pytest.raises(InputError, match="no such scan file"):
        read_scan(tmp_path / "missing.ply")
    with pytest.raises(InputError, match="unknown scan format"):
        read_scan(tmp_path / "scan.abc")
    with pytest.raises(InputError):
        validate_cloud(np.zeros((5, 3, 1)))


@pytest.mark.filterwarnings("error")  # no numpy RuntimeWarning (overflow) on the way
def test_absurd_and_non_finite_coordinates_are_refused_at_the_reader_with_the_line(tmp_path):
    f = tmp_path / "big.xyz"
    f.write_text("# x y z\n0 0 0\n1 0 0\n0 1 0\n1e300 0 1\n")
    with pytest.raises(InputError, match=r"big.xyz:5: point 3 has the coordinate 1e\+300"):
        read_scan(f)
    f.write_text("0 0 0\n1 0 0\n0 1 0\n0 -inf 1\n")
    with pytest.raises(InputError, match=r"big.xyz:4: .*NaN or infinite"):
        read_scan(f)
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, -1e300]])
    (tmp_path / "a.ply").write_bytes(_ply_header("ascii", 4) + b"0 0 0\n1 0 0\n0 1 0\n0 0 -1e300\n")
    with pytest.raises(InputError, match=r"a.ply:11: vertex 3 has the coordinate -1e\+300"):
        read_scan(tmp_path / "a.ply")
    write_ply(tmp_path / "b.ply", pts)
    with pytest.raises(InputError, match=r"b.ply: point 3 \(counting from 0\) has the coord"):
        read_scan(tmp_path / "b.ply")
    np.save(tmp_path / "c.npy", pts * 1.0)
    with pytest.raises(InputError, match="beyond"):
        read_scan(tmp_path / "c.npy")
    ok = pts.copy()
    ok[3, 2] = -1e6  # a large but possible value (a 1 km site in mm) is kept
    np.save(tmp_path / "d.npy", ok)
    assert read_scan(tmp_path / "d.npy")[3, 2] == -1e6


def test_a_ply_without_vertices_says_it_holds_no_points(tmp_path):
    for fmt in ("ascii", "binary_little_endian"):
        (tmp_path / "z.ply").write_bytes(_ply_header(fmt, 0))
        with pytest.raises(InputError, match="declares 0 vertices") as e:
            read_scan(tmp_path / "z.ply")
        assert "expected 0" not in str(e.value)


@pytest.mark.skipif(not hasattr(__import__("os"), "mkfifo"), reason="no FIFOs here")
def test_a_fifo_or_folder_is_not_called_missing(tmp_path):
    import os

    os.mkfifo(tmp_path / "pipe.ply")
    with pytest.raises(InputError, match="not a regular file") as e:
        read_scan(tmp_path / "pipe.ply")
    assert "- with --format" in e.value.hint
    (tmp_path / "d.ply").mkdir()
    with pytest.raises(InputError, match="is a folder"):
        read_scan(tmp_path / "d.ply")


def test_a_file_of_another_format_is_named_not_passed_to_trimesh(tmp_path, cloud):
    write_ply(tmp_path / "s.ply", cloud[:50])
    for fmt in ("stl", "obj", "off", "xyz"):
        with pytest.raises(InputError, match=f"is a PLY, not {fmt.upper()}") as e:
            read_scan(tmp_path / "s.ply", fmt)
        assert "--format ply" in e.value.hint
    # text that is not UTF-8 made trimesh import an optional package (charset_normalizer)
    (tmp_path / "x.stl").write_bytes(b"solid x\n\xff\xfe facet \x80\n")
    with pytest.raises(InputError, match="neither binary STL nor UTF-8 text") as e:
        read_scan(tmp_path / "x.stl")
    assert "No module" not in str(e.value)


def test_pcd_without_open3d_says_how_to_get_it(tmp_path):
    try:  # open3d is not a default dependency
        import open3d  # noqa: F401

        pytest.skip("open3d is installed")
    except ImportError:
        pass
    (tmp_path / "a.pcd").write_bytes(b"# .PCD v0.7\n")
    with pytest.raises(MissingDependencyError) as e:
        read_scan(tmp_path / "a.pcd")
    assert "smnet-cli[open3d]" in e.value.hint and "libusb" in e.value.hint


def test_write_ply_is_atomic_and_refuses_to_clobber(tmp_path, cloud):
    out = tmp_path / "o.ply"
    write_ply(out, cloud[:10])
    with pytest.raises(UsageError):
        write_ply(out, cloud[:5])
    assert len(read_scan(out)) == 10
    write_ply(out, cloud[:5], force=True)
    assert len(read_scan(out)) == 5


def test_a_face_past_the_vertices_is_a_read_error_naming_it(tmp_path):
    """It was an IndexError from deep in the sampler (an "internal error")."""
    from smnet_cli.errors import ReadError
    from smnet_cli.io.scans import read_scan

    head = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
    head += "property float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n"
    p = tmp_path / "m.ply"
    p.write_text(head + "0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 3 9\n")
    with pytest.raises(ReadError, match=r"m.ply: face 1 \(counting from 0\) uses vertex 9"):
        read_scan(p)


def test_written_plys_record_their_frame(tmp_path):
    from smnet_cli.io.scans import read_scan, write_ply

    pts = np.random.default_rng(0).normal(size=(10, 3))
    write_ply(tmp_path / "a.ply", pts, comment="note")
    raw = (tmp_path / "a.ply").read_bytes()
    lines = raw[: raw.index(b"end_header")].decode().splitlines()
    assert "comment smnet frame=metres" in lines and "comment note" in lines
    assert np.allclose(read_scan(tmp_path / "a.ply"), pts)
