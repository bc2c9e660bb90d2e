"""Pose-set diversity: rotation spread, axis spread, per-axis ranges and the missing-move messages."""
from __future__ import annotations

import math

import numpy as np

from core.calib import pose_diversity as pdv
from core.camera import make_T, rot_x, rot_y, rot_z

T_HOME = make_T(rot_y(math.pi), [900.0, 0.0, 600.0])  # tool pointing down


def _poses(rotations):
    """Flange poses = home pose rotated about tool axes by the given 3x3 rotations."""
    return [make_T(T_HOME[:3, :3] @ R, T_HOME[:3, 3] + 10.0 * k) for k, R in enumerate(rotations)]


def test_standard_plan_is_good():
    reqs = pdv.plan_requests(12)
    pivot = np.array([900.0, 0.0, 200.0])
    T = [pdv.apply_request(T_HOME, r, pivot) for r in reqs]
    d = pdv.assess(T)
    assert not d.degenerate and d.ok, d.message()
    assert d.score > 0.95
    assert np.all(d.axis_range_deg >= pdv.TARGET_AXIS_RANGE_DEG)
    assert "varied enough" in d.hint


def test_apply_request_rotates_about_pivot_in_tool_frame():
    pivot = np.array([850.0, 40.0, 100.0])
    req = pdv.PoseRequest(1, (30.0, 0.0, 0.0), "")
    T = pdv.apply_request(T_HOME, req, pivot)
    # Relative rotation in the tool frame is exactly R_x(30 deg).
    np.testing.assert_allclose(T_HOME[:3, :3].T @ T[:3, :3], rot_x(math.radians(30)), atol=1e-12)
    # The pivot keeps its coordinates in the flange frame (rigid rotation about it).
    p_f0 = np.linalg.inv(T_HOME) @ np.append(pivot, 1)
    p_f1 = np.linalg.inv(T) @ np.append(pivot, 1)
    np.testing.assert_allclose(p_f0, p_f1, atol=1e-9)


def test_pair_angles_and_axis_ranges_are_exact():
    d = pdv.assess(_poses([np.eye(3), rot_x(math.radians(30)), rot_y(math.radians(-20))]))
    # pairs: (0,1) 30 deg about X, (0,2) 20 deg about Y, (1,2) the composition.
    expect_12 = math.degrees(math.acos((np.trace(rot_x(math.radians(30)).T @ rot_y(math.radians(-20))) - 1) / 2))
    np.testing.assert_allclose(np.sort(d.pair_angles_deg), np.sort([30.0, 20.0, expect_12]), atol=1e-9)
    assert abs(d.max_pair_angle_deg - max(30.0, expect_12)) < 1e-9
    assert d.axis_range_deg[0] >= 30.0 - 1e-9 and d.axis_range_deg[2] < 6.0


def test_all_about_tool_z_is_degenerate_and_names_missing_axes():
    d = pdv.assess(_poses([rot_z(math.radians(a)) for a in (0, 20, 45, 70, 95, 120, 150)]))
    assert d.degenerate
    assert d.axis_spread_deg < 1e-6
    msg = d.message()
    assert "one axis (the tool Z axis)" in msg
    assert "Rotate about the tool X axis by 20 deg or more, and about the tool Y axis by 20 deg or more." in msg
    assert d.score <= 0.3


def test_all_about_tool_x_names_y_and_z():
    d = pdv.assess(_poses([rot_x(math.radians(a)) for a in (-30, -15, 0, 15, 30, 40)]))
    assert d.degenerate
    assert "the tool X axis" in d.problems[0]
    assert "Rotate about the tool Y axis by 20 deg or more, and about the tool Z axis by 20 deg or more." in d.problems[0]


def test_too_little_rotation():
    rng = np.random.default_rng(3)
    rots = [rot_x(math.radians(a)) @ rot_y(math.radians(b)) for a, b in rng.uniform(-1.5, 1.5, (8, 2))]
    d = pdv.assess(_poses(rots))
    assert d.degenerate
    assert "Too little rotation" in d.problems[0]


def test_too_few_poses():
    d = pdv.assess(_poses([np.eye(3), rot_x(0.5), rot_y(0.5)]))
    assert d.degenerate and "Too few poses: 3 captured" in d.problems[0]


def test_missing_tool_x_is_a_hint_not_a_refusal():
    rots = [np.eye(3), rot_y(math.radians(30)), rot_y(math.radians(-30)), rot_z(math.radians(60)),
            rot_z(math.radians(-60)), rot_y(math.radians(20)) @ rot_z(math.radians(40))]
    d = pdv.assess(_poses(rots))
    assert not d.degenerate
    assert d.hint == "Rotate about the tool X axis by 20 deg or more."
    assert d.axis_range_deg[0] < pdv.TARGET_AXIS_RANGE_DEG  # only what the Y-Z compositions imply


def test_score_grows_with_diversity():
    reqs = pdv.plan_requests(12)
    pivot = np.array([900.0, 0.0, 200.0])
    T = [pdv.apply_request(T_HOME, r, pivot) for r in reqs]
    scores = [pdv.assess(T[:n]).score for n in (2, 5, 8, 12)]
    assert scores == sorted(scores) and scores[0] < 0.35 and scores[-1] > 0.95


def test_plan_requests_longer_than_standard():
    reqs = pdv.plan_requests(16)
    assert len(reqs) == 16 and len({r.rot_deg for r in reqs}) == 16
    assert "tilt +35 deg about tool X" in reqs[1].text
