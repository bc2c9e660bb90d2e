"""Robot pose conventions: a hand-computed case and round trips per convention, and the pose CSV."""
from __future__ import annotations

import math

import numpy as np
import pytest

from core.calib import robot_poses as rp
from core.camera import rot_x, rot_y, rot_z
from core.errors import InputError

# Rotation that maps base x -> y, y -> z, z -> x (120 deg about (1, 1, 1)), written out by hand.
R_CYCLE = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def _random_rotations(rng, n=50):
    q = rng.normal(size=(n, 4))
    return [rp.quat_to_R(x) for x in q]


def _pose_T(R, t=(100.0, -250.0, 730.5)):
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


# ----------------------------------------------------------------------------- xyzquat
def test_xyzquat_hand_computed():
    s = math.sqrt(0.5)
    T = rp.pose_to_T([10, 20, 30, s, 0, 0, s], "xyzquat")  # 90 deg about z
    np.testing.assert_allclose(T[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [10, 20, 30])
    T = rp.pose_to_T([0, 0, 0, 0.5, 0.5, 0.5, 0.5], "xyzquat")
    np.testing.assert_allclose(T[:3, :3], R_CYCLE, atol=1e-12)


def test_xyzquat_round_trip(rng):
    for R in _random_rotations(rng):
        T = _pose_T(R)
        v = rp.T_to_pose(T, "xyzquat")
        assert v[3] >= 0
        np.testing.assert_allclose(rp.pose_to_T(v, "xyzquat"), T, atol=1e-12)


# ----------------------------------------------------------------------------- ABB
def test_abb_quat_hand_computed():
    # ABB q1..q4 = w, x, y, z: [0.5, 0.5, 0.5, 0.5] is the x->y->z->x cycle.
    T = rp.pose_to_T([500, 0, 600, 0.5, 0.5, 0.5, 0.5], "abb-quat")
    np.testing.assert_allclose(T[:3, :3], R_CYCLE, atol=1e-12)
    # A typical ABB "tool down" orientation [0, 0, 1, 0]: 180 deg about base y.
    T = rp.pose_to_T([500, 0, 600, 0, 0, 1, 0], "abb-quat")
    np.testing.assert_allclose(T[:3, :3], [[-1, 0, 0], [0, 1, 0], [0, 0, -1]], atol=1e-12)


def test_abb_quat_round_trip(rng):
    for R in _random_rotations(rng):
        T = _pose_T(R)
        np.testing.assert_allclose(rp.pose_to_T(rp.T_to_pose(T, "abb-quat"), "abb-quat"), T, atol=1e-12)


# ----------------------------------------------------------------------------- KUKA
def test_kuka_abc_hand_computed():
    # A = 90, B = 0, C = 90: Rz(90) Rx(90) = the x->y->z->x cycle (an X-then-Z fixed-axis order
    # would give a different matrix, so this pins the convention).
    T = rp.pose_to_T([0, 0, 0, 90, 0, 90], "kuka-abc")
    np.testing.assert_allclose(T[:3, :3], R_CYCLE, atol=1e-12)
    # A = 90, B = 90, C = 0: Rz(90) Ry(90) written out.
    T = rp.pose_to_T([0, 0, 0, 90, 90, 0], "kuka-abc")
    np.testing.assert_allclose(T[:3, :3], [[0, -1, 0], [0, 0, 1], [-1, 0, 0]], atol=1e-12)
    assert not np.allclose(T[:3, :3], rot_y(math.pi / 2) @ rot_z(math.pi / 2))
    # A alone turns the tool x axis towards base +y.
    T = rp.pose_to_T([0, 0, 0, 90, 0, 0], "kuka-abc")
    np.testing.assert_allclose(T[:3, 0], [0, 1, 0], atol=1e-12)


def test_kuka_abc_round_trip(rng):
    for R in _random_rotations(rng):
        T = _pose_T(R)
        v = rp.T_to_pose(T, "kuka-abc")
        assert -90 <= v[4] <= 90
        np.testing.assert_allclose(rp.pose_to_T(v, "kuka-abc"), T, atol=1e-10)
    # Gimbal lock (B = +-90): the rotation still round-trips.
    for b in (90.0, -90.0):
        T = rp.pose_to_T([1, 2, 3, 30, b, -40], "kuka-abc")
        np.testing.assert_allclose(rp.pose_to_T(rp.T_to_pose(T, "kuka-abc"), "kuka-abc"), T, atol=1e-9)


# ----------------------------------------------------------------------------- Fanuc
def test_fanuc_wpr_hand_computed():
    # W = 90 (about X), P = 0, R = 90 (about Z), fixed axes: Rz(90) Rx(90) = the cycle.
    T = rp.pose_to_T([0, 0, 0, 90, 0, 90], "fanuc-wpr")
    np.testing.assert_allclose(T[:3, :3], R_CYCLE, atol=1e-12)
    # W = 0, P = 90, R = 90: Rz(90) Ry(90).
    T = rp.pose_to_T([0, 0, 0, 0, 90, 90], "fanuc-wpr")
    np.testing.assert_allclose(T[:3, :3], [[0, -1, 0], [0, 0, 1], [-1, 0, 0]], atol=1e-12)
    # W alone is a rotation about base X.
    np.testing.assert_allclose(rp.pose_to_T([0, 0, 0, 30, 0, 0], "fanuc-wpr")[:3, :3], rot_x(math.radians(30)), atol=1e-12)


def test_fanuc_wpr_round_trip_and_kuka_equivalence(rng):
    for R in _random_rotations(rng):
        T = _pose_T(R)
        w, p, r = rp.T_to_pose(T, "fanuc-wpr")[3:]
        np.testing.assert_allclose(rp.pose_to_T([100, -250, 730.5, w, p, r], "fanuc-wpr"), T, atol=1e-10)
        # Same rotation family, angles listed in the opposite order: KUKA (A, B, C) = Fanuc (R, P, W).
        np.testing.assert_allclose(rp.pose_to_T([100, -250, 730.5, r, p, w], "kuka-abc"), T, atol=1e-10)


# ----------------------------------------------------------------------------- errors
def test_bad_values_are_refused():
    with pytest.raises(InputError, match="needs 7 numbers"):
        rp.pose_to_T([0, 0, 0, 1, 0, 0], "xyzquat")
    with pytest.raises(InputError, match="length 2"):
        rp.pose_to_T([0, 0, 0, 2, 0, 0, 0], "abb-quat")
    with pytest.raises(InputError, match="Unknown pose format"):
        rp.pose_to_T([0] * 6, "kuka")


# ----------------------------------------------------------------------------- CSV
def test_csv_parse_each_format(rng):
    R = _random_rotations(rng, 3)
    rows = [(f"img_{i:03d}.png", _pose_T(r, (i * 10.0, 5.0, 600.0))) for i, r in enumerate(R)]
    for fmt in rp.POSE_FORMATS:
        text = "# exported from the controller\n" + rp.write_pose_csv_text(rows, fmt) + "\n"
        got = rp.parse_pose_csv(text, fmt, "poses.csv")
        assert [g.image for g in got] == [r[0] for r in rows]
        for g, (_, T) in zip(got, rows):
            np.testing.assert_allclose(g.T_base_flange, T, atol=1e-5)


def test_csv_hand_written_kuka(tmp_path):
    p = tmp_path / "poses.csv"
    p.write_text("image,x,y,z,a,b,c\nimg1.png, 800, 0, 500, 90, 0, 90\n", encoding="utf-8")
    (row,) = rp.read_pose_csv(p, "kuka-abc")
    assert row.image == "img1.png"
    np.testing.assert_allclose(row.T_base_flange[:3, :3], R_CYCLE, atol=1e-12)
    np.testing.assert_allclose(row.T_base_flange[:3, 3], [800, 0, 500])


@pytest.mark.parametrize(
    "text,fmt,match",
    [
        ("img,x,y,z,a,b,c\na.png,0,0,0,0,0,0\n", "kuka-abc", "header"),
        ("image,x,y,z,a,b,c\na.png,0,0,0,1,0,0\n", "xyzquat", "no 'd' column"),
        ("image,x,y,z,a,b,c,d\na.png,0,0,0,1,0,0,0\n", "kuka-abc", "fourth value"),
        ("image,x,y,z,a,b,c\na.png,0,0,zero,0,0,0\n", "kuka-abc", "line 2.*not all numbers"),
        ("image,x,y,z,a,b,c\na.png,0,0,0,0,0\n", "fanuc-wpr", "line 2"),
        ("image,x,y,z,a,b,c\na.png,0,0,0,0,0,0\na.png,1,0,0,0,0,0\n", "kuka-abc", "listed twice"),
        ("image,x,y,z,a,b,c\n", "kuka-abc", "no poses"),
        ("", "kuka-abc", "empty"),
    ],
)
def test_csv_errors_name_file_and_problem(text, fmt, match):
    with pytest.raises(InputError, match=match) as ei:
        rp.parse_pose_csv(text, fmt, "cell7/poses.csv")
    assert "cell7/poses.csv" in str(ei.value)


def test_read_missing_file(tmp_path):
    with pytest.raises(InputError, match="Cannot read the pose file"):
        rp.read_pose_csv(tmp_path / "nope.csv", "kuka-abc")
