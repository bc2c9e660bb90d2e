"""Perspective bias of circle-grid centres (core.calib.circle_bias) and its correction in
``calibrate_intrinsics`` (QA issue 3, defect 4), against the simulator's ground truth."""
from __future__ import annotations

import numpy as np
import pytest

from calibration_targets.spec import find_target
from core.calib.circle_bias import (circle_centre_bias_px, ellipse_centres_normalised,
                                    ellipse_moments_normalised)
from core.calib.circle_grid import find_circle_grid
from core.calib.detect import Detection, to_gray8
from core.calib.intrinsics import calibrate_intrinsics
from core.camera import CameraModel, apply_T, make_T, rot_x, rot_y, rot_z
from core.sim.board import calibration_poses, render_board


def _dense_centroid_px(cam: CameraModel, T: np.ndarray, centre_mm: np.ndarray, radius_mm: float,
                       n: int = 20000) -> np.ndarray:
    """Independent reference: area centroid (px) of the polygon through n projected boundary points."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.column_stack([centre_mm[0] + radius_mm * np.cos(a), centre_mm[1] + radius_mm * np.sin(a), np.zeros(n)])
    x, y = cam.project(apply_T(T, ring)).T
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    area = cross.sum() / 2
    return np.array([((x + x1) * cross).sum() / (6 * area), ((y + y1) * cross).sum() / (6 * area)])


def _poses(rng, n=6):
    out = []
    for _ in range(n):
        R = rot_z(rng.uniform(-3, 3)) @ rot_x(np.radians(rng.uniform(-60, 60))) \
            @ rot_y(np.radians(rng.uniform(-60, 60)))
        out.append(make_T(R, np.array([rng.uniform(-60, 0), rng.uniform(-50, 0), rng.uniform(250, 500)])))
    return out


@pytest.mark.parametrize("dist", [np.zeros(5), np.array([-0.3, 0.12, 0.001, -0.0008, -0.02])])
def test_bias_matches_dense_boundary_centroid(dist, rng):
    cam = CameraModel.from_sensor(8.0, 5.2, (1280, 1024), dist=dist, principal_offset_px=(6.5, -4.0))
    centres = np.array([[0.0, 0.0], [60.0, 0.0], [0.0, 50.0], [60.0, 50.0], [25.0, 20.0]])
    worst_bias, worst_err = 0.0, 0.0
    for T in _poses(rng):
        for radius in (2.0, 7.0, 12.0):
            bias = circle_centre_bias_px(cam.K, cam.dist, T, centres, radius)
            proj = cam.project(apply_T(T, np.column_stack([centres, np.zeros(len(centres))])))
            for c, b, p in zip(centres, bias, proj):
                ref = _dense_centroid_px(cam, T, c, radius) - p
                err = float(np.linalg.norm(b - ref))
                worst_bias = max(worst_bias, float(np.linalg.norm(ref)))
                worst_err = max(worst_err, err)
                # pinhole: exact (conic); with distortion: a 2nd-order local expansion
                assert err <= (1e-4 if not dist.any() else max(2e-3, 0.01 * np.linalg.norm(ref))), (T, radius, c)
    assert worst_bias > 0.5          # the effect is real at these tilts and sizes
    print(f"worst bias {worst_bias:.3f} px, worst error of the expansion {worst_err:.2e} px")
    assert worst_err < 0.01


def test_closed_form_centre_and_fronto_parallel(rng):
    T = _poses(rng, 1)[0]
    centres = rng.uniform(-50, 50, (20, 2))
    e1, p1 = ellipse_centres_normalised(T, centres, 4.0)
    e2, M, p2 = ellipse_moments_normalised(T, centres, 4.0)
    assert np.allclose(e1, e2, atol=1e-12) and np.allclose(p1, p2, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    # a board square-on to a distortion-free camera: the ellipse is a circle, no bias
    K = np.array([[1500.0, 0, 640], [0, 1500, 512], [0, 0, 1]])
    fronto = make_T(np.eye(3), np.array([-30.0, -20.0, 400.0]))
    assert np.abs(circle_centre_bias_px(K, None, fronto, centres, 4.0)).max() < 1e-9


@pytest.fixture(scope="module")
def rendered_acircles():
    """12 rendered 1280x1024 views of OpenCV's asymmetric grid (14 mm dots), tilted 20-55 deg."""
    cam = CameraModel.from_sensor(8.0, 5.2, (1280, 1024), dist=np.array([-0.22, 0.09, 0.0004, -0.0003, 0.0]),
                                  principal_offset_px=(6.5, -4.0))
    spec = find_target("acircles_4x11_20mm")
    rng = np.random.default_rng(5)
    dets = []
    for k, T in enumerate(calibration_poses(cam, spec, 12, rng)):
        img, _ = render_board(cam, T, spec, rng=rng, read_noise_dn=1.5, blur_sigma_px=0.8, background="room",
                              hand=True, light_gradient=0.3, light_angle_rad=float(rng.uniform(0, 6.28)))
        pts = find_circle_grid(to_gray8(img), spec)
        if pts is not None:
            dets.append(Detection(True, pts, spec.object_points(), np.arange(spec.n_points), cam.size, name=f"v{k}"))
    return cam, spec, dets


def test_circle_grid_calibration_is_unbiased(rendered_acircles):
    from bench.camera import model_error_px

    cam, spec, dets = rendered_acircles
    assert len(dets) >= 11

    def errors(res):
        f = max(abs(res.camera.fx - cam.fx) / cam.fx, abs(res.camera.fy - cam.fy) / cam.fy) * 100
        return f, model_error_px(cam, res.camera)[1]

    raw = calibrate_intrinsics(dets, model="radial2-tangential", holdout=False)
    fixed = calibrate_intrinsics(dets, model="radial2-tangential", holdout=False, target=spec)
    f_raw, m_raw = errors(raw)
    f_fix, m_fix = errors(fixed)
    print(f"focal {f_raw:.4f} -> {f_fix:.4f} %, model {m_raw:.3f} -> {m_fix:.3f} px, rms {raw.rms_px:.4f} -> "
          f"{fixed.rms_px:.4f} px, {fixed.circle_bias_passes} passes, bias up to {fixed.circle_bias_max_px:.2f} px")
    assert raw.circle_bias_passes == 0 and 1 <= fixed.circle_bias_passes <= 4
    assert f_raw > 0.02 and m_raw > 0.15           # without the correction: biased (precondition)
    assert f_fix <= 0.01 and m_fix < 0.05           # with it: the bars of a chessboard
    assert fixed.rms_px < raw.rms_px and fixed.circle_bias_max_px > 0.5
    assert "perspective bias" in fixed.summary()
    # the corrected points are the true projections of the circle centres: the fitted model's
    # residuals are at the detector's noise level
    assert fixed.rms_px < 0.03


def test_verify_corrects_circle_views_too(rendered_acircles):
    """--verify of a circle-grid calibration on circle views: with the target given, the true
    camera fits the corrected centres at the detector's noise level; without it the bias shows
    (mostly absorbed by the fitted pose, so the difference is a factor ~1.8, not the raw bias)."""
    from core.calib.intrinsics import verify_intrinsics

    cam, spec, dets = rendered_acircles
    plain = verify_intrinsics(cam, dets)
    fixed = verify_intrinsics(cam, dets, target=spec)
    assert fixed.rms_px < 0.012 and plain.rms_px > 1.4 * fixed.rms_px   # the pose absorbs most of the bias
