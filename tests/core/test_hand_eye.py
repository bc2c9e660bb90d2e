"""Hand-eye calibration against simulator ground truth (fast path: exact corner projections + noise)."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from core.calib import hand_eye as he
from core.calib import pose_diversity as pdv
from core.camera import CameraModel, apply_T, invert_T, look_at, make_T, rot_x, rot_y, rot_z
from core.errors import CalibrationError
from core.sim.hand_eye_scene import corner_observations, make_hand_eye_scene
from core.sim.robot import perturb_pose

BAR_ROT_DEG = 0.05
BAR_TRANS_MM = 0.2


def _views(img, obj):
    return [he.BoardView(i, o, f"v{k}") for k, (i, o) in enumerate(zip(img, obj))]


def _errors(result, T_true):
    return {c.method.split()[0]: he.transform_error(c.T_X, T_true) for c in result.candidates if c.ok}


def test_projection_matches_opencv_and_jacobian_is_exact():
    cam = CameraModel.paper_default()
    rng = np.random.default_rng(0)
    p = rng.normal(0, 30, (40, 3)) + [0, 0, 300]
    uv, J = he.project_with_jacobian(cam, p)
    uv_cv, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), cam.K, cam.dist)
    np.testing.assert_allclose(uv, uv_cv.reshape(-1, 2), atol=1e-9)
    h = 1e-4
    Jn = np.stack([(he.project_with_jacobian(cam, p + e)[0] - he.project_with_jacobian(cam, p - e)[0]) / (2 * h)
                   for e in np.eye(3) * h], -1)
    np.testing.assert_allclose(J, Jn, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("setup", he.SETUPS)
def test_problem_jacobian_matches_finite_differences(setup):
    from scipy.optimize._numdiff import approx_derivative

    cam = CameraModel.paper_default()
    rng = np.random.default_rng(1)
    X0 = make_T(rot_x(0.3) @ rot_z(1.0), [10, -60, 200])
    Y0 = make_T(rot_y(2.9) @ rot_x(0.2), [900, 20, 5])
    Tb = [make_T(rot_x(rng.normal()) @ rot_y(rng.normal()), rng.normal(0, 300, 3)) for _ in range(3)]
    views = [he.BoardView(rng.normal(0, 1, (5, 2)), np.column_stack([rng.normal(0, 20, (5, 2)), np.zeros(5)])) for _ in range(3)]
    pr = he._Problem(Tb, setup, views, cam, he.NoiseModel(0.1, 0.1, 0.02))
    x = rng.normal(0, 0.05, 12 + 18)

    def f(x):
        return pr.evaluate(X0, Y0, x[:6], x[6:12], x[12:].reshape(3, 6), False)[0]

    _, jXY, jP = pr.evaluate(X0, Y0, x[:6], x[6:12], x[12:].reshape(3, 6))
    Jn = approx_derivative(f, x, method="3-point", abs_step=1e-6)
    rows = np.repeat(pr.idx, 2)
    Jd = np.stack([Jn[np.arange(len(rows)), 12 + 6 * rows + c] for c in range(6)], 1)
    assert np.abs(jXY - Jn[:, :12]).max() <= 1e-5 * np.abs(Jn[:, :12]).max()
    assert np.abs(jP - Jd).max() <= 1e-5 * np.abs(Jd).max()


def test_bar_eye_in_hand_12_poses():
    """Issue bar: 12 poses, pose noise 0.1 mm / 0.02 deg, normal image noise (0.05 px corners)."""
    errs = []
    for seed in range(10):
        scene = make_hand_eye_scene(seed=seed, n_poses=12, pose_noise_mm=0.1, pose_noise_deg=0.02)
        Tb, img, obj = corner_observations(scene, 0.05, np.random.default_rng(100 + seed))
        res = he.calibrate_hand_eye(Tb, _views(img, obj), scene.camera)
        assert res.method.startswith("refined")
        e = _errors(res, scene.robot.T_flange_cam)
        assert e["refined"][0] <= BAR_ROT_DEG and e["refined"][1] <= BAR_TRANS_MM, e["refined"]
        errs.append(e)
        # The result file fields are consistent with the result.
        np.testing.assert_allclose(res.T_flange_cam, res.T_X)
        assert res.residuals.rms_px > 0 and res.residuals.rms_mm > 0 and res.residuals.rms_deg > 0
    # Better than every OpenCV method alone (mean over the seeds, rotation and translation).
    mean = {m: np.mean([e[m] for e in errs], axis=0) for m in errs[0]}
    for m, v in mean.items():
        if m != "refined":
            assert mean["refined"][0] < v[0] and mean["refined"][1] < v[1], (m, v, mean["refined"])


def _eye_to_hand_case(seed, n=12, pose_mm=0.1, pose_deg=0.02, corner_px=0.05):
    """Camera fixed above the table, board held by the flange, flange turning about the board centre."""
    from calibration_targets.spec import find_target

    rng = np.random.default_rng(seed)
    cam = CameraModel.paper_default()
    spec = find_target("chessboard_9x6_7mm")
    obj = spec.object_points()
    c_board = obj.mean(axis=0)
    T_base_cam = look_at([700.0, 300.0, 900.0], [700.0, 300.0, 400.0], up=(1, 0, 0))
    T_flange_board = make_T(rot_x(math.radians(180)) @ rot_z(0.2), [12.0, -8.0, 40.0]) @ make_T(np.eye(3), -c_board)
    # Start: board facing the camera at 420 mm (board normal along -cam z).
    T_cam_board0 = make_T(np.eye(3), [0.0, 0.0, 420.0]) @ make_T(np.eye(3), -c_board)
    T_f0 = T_base_cam @ T_cam_board0 @ invert_T(T_flange_board)
    pivot = apply_T(T_base_cam @ T_cam_board0, c_board)
    Tb, img = [], []
    for r in pdv.plan_requests(n):
        T = pdv.apply_request(T_f0, r, pivot)
        T_cb = invert_T(T_base_cam) @ T @ T_flange_board
        uv = cam.project(apply_T(T_cb, obj))
        img.append(uv + rng.normal(0, corner_px, uv.shape))
        Tb.append(perturb_pose(T, rng, pose_mm, pose_deg))
    return cam, Tb, img, [obj] * n, T_base_cam, T_flange_board


def test_eye_to_hand_meets_the_same_bar():
    for seed in range(3):
        cam, Tb, img, obj, T_base_cam, T_flange_board = _eye_to_hand_case(seed)
        res = he.calibrate_hand_eye(Tb, _views(img, obj), cam, setup="eye-to-hand")
        rot, trans = he.transform_error(res.T_base_cam, T_base_cam)
        assert rot <= BAR_ROT_DEG and trans <= BAR_TRANS_MM, (rot, trans)
        r2, t2 = he.transform_error(res.T_flange_board, T_flange_board)
        assert r2 <= 0.1 and t2 <= 0.5
        with pytest.raises(AttributeError):
            res.T_flange_cam


def test_noise_free_is_exact():
    scene = make_hand_eye_scene(seed=3, pose_noise_mm=0.0, pose_noise_deg=0.0)
    Tb, img, obj = corner_observations(scene, 0.0, np.random.default_rng(0))
    res = he.calibrate_hand_eye(Tb, _views(img, obj), scene.camera)
    rot, trans = he.transform_error(res.T_X, scene.robot.T_flange_cam)
    assert rot < 1e-4 and trans < 1e-3
    rot, trans = he.transform_error(res.T_Y, scene.T_base_board)
    assert rot < 1e-4 and trans < 1e-3
    assert res.residuals.rms_px < 1e-3


def test_degenerate_pose_set_is_refused_with_the_missing_move():
    scene = make_hand_eye_scene(seed=0)
    reqs = [pdv.PoseRequest(k, (0.0, 0.0, a), "") for k, a in enumerate((0, 20, 40, 60, -20, -40, -60, 80))]
    scene = make_hand_eye_scene(seed=0, requests=reqs)
    Tb, img, obj = corner_observations(scene, 0.05, np.random.default_rng(0))
    with pytest.raises(CalibrationError) as ei:
        he.calibrate_hand_eye(Tb, _views(img, obj), scene.camera)
    msg = str(ei.value)
    assert "about one axis" in msg and "tool X axis by 20 deg or more" in msg


def test_too_few_poses_refused():
    scene = make_hand_eye_scene(seed=0, n_poses=4)
    Tb, img, obj = corner_observations(scene, 0.05, np.random.default_rng(0))
    with pytest.raises(CalibrationError, match="Too few poses: 4 captured"):
        he.calibrate_hand_eye(Tb, _views(img, obj), scene.camera)


def _patched_calibrate(monkeypatch, bad: dict):
    real = cv2.calibrateHandEye

    def fake(Rg, tg, Rc, tc, method):
        for name, kind in bad.items():
            if method == he.OPENCV_METHODS[name]:
                if kind == "nan":
                    return np.full((3, 3), np.nan), np.full((3, 1), np.nan)
                if kind == "skew":
                    return np.eye(3) * 1.3, np.zeros((3, 1))
                if kind == "raise":
                    raise cv2.error("simulated OpenCV failure")
        return real(Rg, tg, Rc, tc, method=method)

    monkeypatch.setattr(he.cv2, "calibrateHandEye", fake)


def test_nan_or_non_orthonormal_method_never_reaches_the_result(monkeypatch):
    scene = make_hand_eye_scene(seed=1)
    Tb, img, obj = corner_observations(scene, 0.05, np.random.default_rng(1))
    _patched_calibrate(monkeypatch, {"park": "nan", "horaud": "skew", "tsai": "raise"})
    res = he.calibrate_hand_eye(Tb, _views(img, obj), scene.camera)
    by = {c.method: c for c in res.candidates}
    assert not by["park"].ok and "NaN" in by["park"].note
    assert not by["horaud"].ok and "not a rotation" in by["horaud"].note
    assert not by["tsai"].ok and "failed on this pose set (simulated OpenCV failure)" in by["tsai"].note
    assert all(by[m].T_X is None for m in ("park", "horaud", "tsai"))
    assert np.all(np.isfinite(res.T_X)) and he.is_rotation(res.T_X[:3, :3])
    assert any("park" in n for n in res.notes)
    rot, trans = he.transform_error(res.T_X, scene.robot.T_flange_cam)
    assert rot <= BAR_ROT_DEG and trans <= BAR_TRANS_MM


def test_all_methods_failing_is_a_calibration_error(monkeypatch):
    scene = make_hand_eye_scene(seed=1)
    Tb, img, obj = corner_observations(scene, 0.05, np.random.default_rng(1))
    _patched_calibrate(monkeypatch, {m: "nan" for m in he.OPENCV_METHODS})
    with pytest.raises(CalibrationError, match="No hand-eye method gave a usable result"):
        he.calibrate_hand_eye(Tb, _views(img, obj), scene.camera)


def test_wrong_pose_convention_is_flagged():
    """Poses read with the wrong Euler order give residuals far above the noise, and a note saying so."""
    from core.calib import robot_poses as rp

    scene = make_hand_eye_scene(seed=2)
    Tb, img, obj = corner_observations(scene, 0.05, np.random.default_rng(2))
    wrong = [rp.pose_to_T(rp.T_to_pose(T, "kuka-abc"), "fanuc-wpr") for T in Tb]  # A,B,C read as W,P,R
    res = he.calibrate_hand_eye(wrong, _views(img, obj), scene.camera, check_poses=False)
    assert res.residuals.score > 5 and not res.acceptable and any("pose format" in n for n in res.notes)


def test_candidates_report_residuals_in_px_mm_deg():
    scene = make_hand_eye_scene(seed=4)
    Tb, img, obj = corner_observations(scene, 0.05, np.random.default_rng(4))
    res = he.calibrate_hand_eye(Tb, _views(img, obj), scene.camera)
    for c in res.candidates:
        if c.ok:
            r = c.residuals
            assert len(r.per_view_rms_px) == 12 and np.isfinite([r.rms_px, r.rms_mm, r.rms_deg, r.score]).all()
    # The refined candidate's implied pose noise is of the order of the simulated one.
    r = res.residuals
    assert 0.02 < r.pose_rms_mm < 0.2 and 0.003 < r.pose_rms_deg < 0.04
    assert res.image_sigma_px == pytest.approx(0.05, rel=0.35)
