"""The one PLY point-cloud reader/writer (core/io/pointcloud.py) and the scan session's use of it."""
from __future__ import annotations

import numpy as np
import pytest

from core.errors import InputError
from core.io.pointcloud import encode_ply, read_ply, write_ply
from core.io.scan_session import ply_bytes, read_points_ply

N = 321


@pytest.fixture
def cloud(rng):
    pts = rng.normal(size=(N, 3)) * 50.0 + np.array([0.0, 200.0, -3.0])
    pts[0] = [1e-300, -1e300, np.pi]                     # extremes survive float64 storage bit for bit
    return pts


def _header(raw: bytes) -> list[str]:
    return raw[: raw.index(b"end_header")].decode("ascii").splitlines()


def _options(rng):
    """Every option of the writer: (name, write kwargs, expected properties read back)."""
    inten = rng.uniform(0, 4095, N)
    colors = rng.integers(0, 256, (N, 3))
    flags = rng.random(N) < 0.3
    f32 = rng.normal(size=N).astype(np.float32)
    i32 = rng.integers(-2**31, 2**31 - 1, N).astype(np.int32)
    return [
        ("plain", {}, {}),
        ("intensity", {"intensity": inten}, {"intensity": inten.astype(np.float32)}),
        ("colors", {"colors": colors}, {"red": colors[:, 0], "green": colors[:, 1], "blue": colors[:, 2]}),
        ("extra", {"extra": {"repaired": flags, "score": f32, "label": i32}},
         {"repaired": flags.astype(float), "score": f32, "label": i32}),
        ("all+comment", {"intensity": inten, "colors": colors, "extra": {"repaired": flags},
                         "comment": "frame camera (mm)\nsecond line"},
         {"intensity": inten.astype(np.float32), "red": colors[:, 0], "repaired": flags.astype(float)}),
    ]


def test_every_writer_option_round_trips_exact_xyz(tmp_path, cloud, rng):
    import open3d as o3d

    for name, kw, expect in _options(rng):
        path = write_ply(tmp_path / f"{name}.ply", cloud, **kw)
        d = read_ply(path)
        np.testing.assert_array_equal(d["points"], cloud)          # exact: double x y z
        assert d["points"].dtype == np.float64
        assert set(d) == {"points", *expect} | ({"red", "green", "blue"} if "colors" in kw else set())
        for prop, values in expect.items():
            np.testing.assert_array_equal(d[prop], np.asarray(values, np.float64))
        # the same bytes through the scan session's reader
        np.testing.assert_array_equal(read_points_ply(path)["points"], cloud)
        # an independent reader agrees (open3d reads x y z as double)
        pc = o3d.io.read_point_cloud(str(path))
        np.testing.assert_array_equal(np.asarray(pc.points)[1:], cloud[1:])
        assert not list(tmp_path.glob(".*.tmp"))                    # atomic write leaves no temp file
    h = _header((tmp_path / "all+comment.ply").read_bytes())
    assert h == ["ply", "format binary_little_endian 1.0", "comment weldscope schema_version 1", "comment units mm",
                 "comment frame camera (mm)", "comment second line", f"element vertex {N}",
                 "property double x", "property double y", "property double z", "property float intensity",
                 "property uchar red", "property uchar green", "property uchar blue", "property uchar repaired"]


def test_scan_session_points_ply_is_the_documented_layout(tmp_path, cloud, rng):
    """docs/scan-format.md: double x y z, float intensity, uchar repaired; comments schema, units, frame."""
    inten = rng.uniform(0, 255, N)
    rep = rng.random(N) < 0.2
    for kw, props in (({}, []), ({"intensity": inten}, ["float intensity"]), ({"repaired": rep}, ["uchar repaired"]),
                      ({"intensity": inten, "repaired": rep}, ["float intensity", "uchar repaired"])):
        raw = ply_bytes(cloud, frame="base", **kw)
        assert _header(raw) == ["ply", "format binary_little_endian 1.0", "comment weldscope schema_version 1",
                                "comment units mm", "comment frame base",
                                "comment weldscope-scan points (repaired: 1 = filled in)", f"element vertex {N}",
                                "property double x", "property double y", "property double z",
                                *[f"property {p}" for p in props]]
        item = 24 + 4 * ("intensity" in kw) + ("repaired" in kw)
        assert len(raw) == raw.index(b"end_header\n") + len(b"end_header\n") + N * item
        path = tmp_path / "points.ply"
        path.write_bytes(raw)
        d = read_points_ply(path)
        np.testing.assert_array_equal(d["points"], cloud)
        if "repaired" in kw:
            np.testing.assert_array_equal(d["repaired"] > 0.5, rep)
        if "intensity" in kw:
            np.testing.assert_array_equal(d["intensity"], inten.astype(np.float32))


def test_empty_cloud_and_other_encodings(tmp_path):
    d = read_ply(write_ply(tmp_path / "e.ply", np.zeros((0, 3))))
    assert d["points"].shape == (0, 3)
    # ASCII with a face element before and after the vertices (MeshLab writes meshes like this)
    head = "ply\nformat ascii 1.0\ncomment x\n"
    face = "element face 1\nproperty list uchar int vertex_indices\n"
    vert = "element vertex 2\nproperty float x\nproperty float y\nproperty float z\nproperty uchar q\n"
    for text, body in ((head + vert + face, "1 2 3 7\n4.5 5 -6 9\n3 0 1 1\n"),
                       (head + face + vert, "3 0 1 1\n1 2 3 7\n4.5 5 -6 9\n")):
        (tmp_path / "a.ply").write_text(text + "end_header\n" + body)
        d = read_ply(tmp_path / "a.ply")
        np.testing.assert_array_equal(d["points"], [[1, 2, 3], [4.5, 5, -6]])
        np.testing.assert_array_equal(d["q"], [7, 9])
    # binary with a fixed-size element before the vertices
    pre = np.array([(1, 2.5)], dtype=[("a", "<i4"), ("b", "<f4")]).tobytes()
    xyz = np.array([[1.25, -2, 3], [4, 5, 6]], "<f4")
    (tmp_path / "b.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nelement camera 1\nproperty int a\n"
                                     b"property float b\nelement vertex 2\nproperty float x\nproperty float y\n"
                                     b"property float z\nend_header\n" + pre + xyz.tobytes())
    np.testing.assert_array_equal(read_ply(tmp_path / "b.ply")["points"], xyz.astype(float))


def test_damaged_files_name_the_file_and_the_problem(tmp_path, cloud):
    def err(raw: bytes | None, name: str = "x.ply") -> str:
        p = tmp_path / name
        if raw is not None:
            p.write_bytes(raw)
        with pytest.raises(InputError) as e:
            read_ply(p)
        assert str(p) in str(e.value)
        return str(e.value)

    assert "does not exist" in err(None, "missing.ply")
    assert "not a PLY file" in err(b"\x00garbage")
    raw = encode_ply(cloud[:100], extra={"repaired": np.ones(100, bool)})
    assert "holds 50 of its 100 points" in err(raw[: len(raw) - 50 * 25])
    ascii_head = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
    assert "holds 2 of its 3 points" in err(ascii_head + b"end_header\n1 2 3\n4 5 6\n")
    assert "damaged" in err(ascii_head + b"end_header\n1 2 3\n4 five 6\n7 8 9\n")
    assert "binary_big_endian" in err(b"ply\nformat binary_big_endian 1.0\nelement vertex 0\nproperty float x\nend_header\n")
    assert "no 'z' property" in err(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                                    b"end_header\n1 2\n")
    assert "list properties" in err(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty list uchar int x\nend_header\n1 2\n")
    assert "unsupported vertex property 'half x'" in err(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty half x\n"
                                                        b"end_header\n1\n")
    assert "count is not a number" in err(b"ply\nformat ascii 1.0\nelement vertex many\nend_header\n")
    with pytest.raises(InputError, match="has 3 values for 5 points"):
        encode_ply(np.zeros((5, 3)), extra={"w": np.ones(3)})
    with pytest.raises(InputError, match="type int64"):
        encode_ply(np.zeros((2, 3)), extra={"w": np.array([1, 2], np.int64)})
