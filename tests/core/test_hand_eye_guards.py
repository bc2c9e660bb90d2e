"""Guards of the hand-eye solve found by the QA audit (issue 5): wrong position units, too little
rotation, the uncertainty of the result, OpenCV log lines, the 180 deg pair of the plan, far-off
methods. Ground truth from the simulator (fast path: exact corner projections + noise)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from core.calib import hand_eye as he
from core.calib import pose_diversity as pdv
from core.errors import CalibrationError
from core.sim.hand_eye_scene import corner_observations, make_hand_eye_scene

#: QA set "weak2": tilts +-3-6 deg, turns +-10 deg; largest pair rotation 19.9 deg, 1.08 mm error.
WEAK2 = [(0, 0, 0), (0, 0, 10), (0, 0, -10), (6, 0, 0), (-6, 0, 0), (0, 6, 0), (0, -6, 0), (4, 4, 0), (-4, -4, 5),
         (3, -3, -5)]
#: Twice as much rotation as weak2 (largest pair above the 20 deg floor) but still a weak set.
MEDIUM = [(0, 0, 0), (0, 0, 25), (0, 0, -25), (15, 0, 0), (-15, 0, 0), (0, 15, 0), (0, -15, 0), (10, 10, 0),
          (-10, -10, 10), (8, -8, -10)]


def _requests(moves):
    return [pdv.PoseRequest(k, tuple(float(v) for v in m), "") for k, m in enumerate(moves)]


def _case(seed=0, moves=None, corner_px=0.05):
    scene = make_hand_eye_scene(seed=seed, requests=None if moves is None else _requests(moves))
    Tb, img, obj = corner_observations(scene, corner_px, np.random.default_rng([seed, 5]))
    return scene, Tb, [he.BoardView(i, o, f"v{k}") for k, (i, o) in enumerate(zip(img, obj))]


def _scaled(Tb, factor):
    out = [np.array(T, float) for T in Tb]
    for T in out:
        T[:3, 3] /= factor
    return out


@pytest.fixture(scope="module")
def standard():
    scene, Tb, views = _case(seed=11)
    return scene, Tb, views, he.calibrate_hand_eye(Tb, views, scene.camera)


# ----------------------------------------------------------------------------- defect 1: units
def test_positions_in_metres_are_refused(standard):
    scene, Tb, views, _ = standard
    with pytest.raises(CalibrationError, match="look like metres") as ei:
        he.calibrate_hand_eye(_scaled(Tb, 1000.0), views, scene.camera)
    assert "mm" in str(ei.value)
    d = pdv.assess(_scaled(Tb, 1000.0))
    assert d.degenerate and d.max_travel_mm < 1.0
    # Eye-to-hand (board on the flange) may turn in place: only a hint there.
    d2 = pdv.assess(_scaled(Tb, 1000.0), setup="eye-to-hand")
    assert not any("metres" in p for p in d2.problems) and any("metres" in h for h in d2.hints)


@pytest.mark.parametrize("factor, word", [(10.0, "centimetres"), (25.4, "inches")])
def test_positions_in_cm_or_inches_are_refused_by_the_scale(standard, factor, word):
    scene, Tb, views, _ = standard
    assert not pdv.assess(_scaled(Tb, factor)).degenerate  # they still travel more than a few mm
    with pytest.raises(CalibrationError, match=word):
        he.calibrate_hand_eye(_scaled(Tb, factor), views, scene.camera)


def test_wrong_board_square_size_is_refused(standard):
    scene, Tb, _, _ = standard
    # The board in the cell has 7 mm squares; the calibration is told 10 mm.
    views = [he.BoardView(v.image_points_px, v.object_points_mm * (10.0 / 7.0), v.name) for v in standard[2]]
    with pytest.raises(CalibrationError, match="square size"):
        he.calibrate_hand_eye(Tb, views, scene.camera)


def test_scale_is_one_for_positions_in_mm(standard):
    scene, Tb, views, res = standard
    assert res.position_scale == pytest.approx(1.0, abs=0.02)
    T_cb = [he.board_pose_pnp(v, scene.camera)[0] for v in views]
    s, sigma, free = he.position_scale(Tb, T_cb, scene.robot.T_flange_cam[:3, :3])
    assert abs(s - 1.0) < 4 * sigma + 0.005 and free > 5.0
    # A robot pivoting exactly about the board makes the scale unobservable: NaN, not a refusal.
    exact = make_hand_eye_scene(seed=11, recentre_mm=0.0)
    Tb0, img, obj = corner_observations(exact, 0.05, np.random.default_rng(1))
    T_cb0 = [he.board_pose_pnp(he.BoardView(i, o), exact.camera)[0] for i, o in zip(img, obj)]
    assert math.isnan(he.position_scale(Tb0, T_cb0, exact.robot.T_flange_cam[:3, :3])[0])


# ----------------------------------------------------------------------------- defect 2: weak rotation
def test_qa_weak2_set_is_refused_and_really_is_weak():
    scene, Tb, views = _case(seed=3, moves=WEAK2)
    with pytest.raises(CalibrationError, match="Too little rotation: the poses differ by at most 19.9 deg"):
        he.calibrate_hand_eye(Tb, views, scene.camera)
    d = pdv.assess(Tb)
    assert d.degenerate and d.score <= 0.3
    # The refusal is justified: forced through, the result is far off the truth and says so.
    res = he.calibrate_hand_eye(Tb, views, scene.camera, check_poses=False)
    rot, trans = he.transform_error(res.T_flange_cam, scene.robot.T_flange_cam)
    assert trans > 0.3 or rot > 0.06
    assert not res.acceptable and any("too uncertain" in p for p in res.problems)


def test_uncertainty_predicts_the_error_and_weak_sets_are_not_acceptable(standard):
    _, _, _, res = standard
    assert res.acceptable and res.problems == []
    u = res.uncertainty
    assert 0.04 < u.position_mm < 0.15 and 0.005 < u.rotation_deg < 0.03
    assert len(u.sigma_mm) == 3 and u.position_mm == pytest.approx(float(np.linalg.norm(u.sigma_mm)))
    # Over seeds, the stated 1-sigma uncertainty matches the actual error against the truth.
    pred, err = [], []
    for seed in range(6):
        scene, Tb, views = _case(seed=20 + seed, moves=MEDIUM)
        r = he.calibrate_hand_eye(Tb, views, scene.camera)
        assert not r.acceptable and "too uncertain" in r.problems[0] and "0.30 mm" in r.problems[0]
        pred.append((r.uncertainty.position_mm, r.uncertainty.rotation_deg))
        rot, trans = he.transform_error(r.T_flange_cam, scene.robot.T_flange_cam)
        err.append((trans, rot))
    pred, err = np.array(pred), np.array(err)
    ratio = np.sqrt((err**2).mean(axis=0)) / pred.mean(axis=0)
    assert np.all((ratio > 0.5) & (ratio < 1.8)), ratio
    assert pred[:, 0].mean() > 0.3  # the weak set is more than 3x less certain than the standard one


# ----------------------------------------------------------------------------- minors
def test_opencv_log_lines_do_not_leak(capfd):
    small = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 2), (1, 1, 0), (-1, 0, 1), (0, -1, -1), (1, -1, 1)]
    scene, Tb, views = _case(seed=0, moves=small)
    capfd.readouterr()
    he.calibrate_hand_eye(Tb, views, scene.camera, check_poses=False, methods=("tsai", "park"))
    err = capfd.readouterr().err
    assert "[ERROR" not in err and "calibrateHandEye" not in err


def test_standard_plan_has_no_180_deg_pair_and_daniilidis_works():
    reqs = pdv.plan_requests(16)
    R = [pdv.request_rotation(r) for r in reqs]
    worst = max(he.rotation_angle_deg(a.T @ b) for i, a in enumerate(R) for b in R[i + 1:])
    assert worst <= pdv.MAX_PLAN_PAIR_DEG
    scene, Tb, views = _case(seed=4)
    res = he.calibrate_hand_eye(Tb, views, scene.camera, methods=("daniilidis",))
    c = res.candidate("daniilidis")
    assert c.ok
    rot, trans = he.transform_error(c.T_X, scene.robot.T_flange_cam)
    assert rot < 0.1 and trans < 0.5


def test_far_off_method_is_marked_failed_not_valid():
    # The old plan's consecutive +90 / -90 deg turns (a 180 deg motion) break OpenCV's Daniilidis.
    old = [(0, 0, 0), (35, 0, 0), (-35, 0, 0), (0, 35, 0), (0, -35, 0), (0, 0, 90), (0, 0, -90), (25, 25, 90),
           (-25, 25, -90), (25, -25, 90), (-25, -25, -90), (20, -20, 150)]
    scene, Tb, views = _case(seed=2, moves=old)
    res = he.calibrate_hand_eye(Tb, views, scene.camera)
    c = res.candidate("daniilidis")
    rot, trans = he.transform_error(c.T_X, scene.robot.T_flange_cam)
    assert trans > 5.0  # truth: it really is far off
    assert not c.ok and "marked failed" in c.note and c.residuals is not None
    assert res.method.startswith("refined") and "daniilidis" not in res.method
