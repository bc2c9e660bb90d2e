"""Point-symmetry corner refinement against the renderer's exact corner projections."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from calibration_targets.spec import find_target
from core.calib.corner_refine import refine_symmetric
from core.calib.detect import detect_target
from core.camera import CameraModel
from core.sim.board import calibration_poses, pose_from_params, render_board


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt((np.asarray(e) ** 2).sum(axis=1).mean()))


@pytest.fixture(scope="module")
def cam():
    return CameraModel.paper_default()


@pytest.fixture(scope="module")
def tilted_views(cam):
    """Three designed calibration views (tilted 20-55 deg, board filling the field) and truth."""
    spec = find_target("chessboard_12x9_5mm")
    poses = calibration_poses(cam, spec, 3, np.random.default_rng(7))
    views = []
    for k, T in enumerate(poses):
        img, truth = render_board(cam, T, spec, rng=np.random.default_rng(k), read_noise_dn=1.5,
                                  blur_sigma_px=0.8, background="room", light_gradient=0.3, light_angle_rad=k)
        views.append((img, truth["corners_px"]))
    return spec, views


def test_beats_cornersubpix_on_tilted_noisy_views(tilted_views):
    spec, views = tilted_views
    e_sym, e_sub = [], []
    for img, truth in views:
        sym = detect_target(img, spec)
        sub = detect_target(img, spec, refine="subpix")
        assert sym.found and sub.found
        e_sym.append(sym.image_points - truth)
        e_sub.append(sub.image_points - truth)
    rms_sym, rms_sub = _rms(np.concatenate(e_sym)), _rms(np.concatenate(e_sub))
    # cornerSubPix leaves ~0.035 px of pixel locking here; the symmetric fit ~0.01 px.
    assert rms_sym < 0.016, rms_sym
    assert rms_sym < 0.5 * rms_sub, (rms_sym, rms_sub)
    assert np.abs(np.concatenate(e_sym)).max() < 0.06


def test_additive_light_ramp_does_not_pull_the_corner(tilted_views):
    spec, views = tilted_views
    img, truth = views[0]
    start = detect_target(img, spec, refine="subpix").image_points
    h, w = img.shape[:2]
    ramp = np.linspace(0, 60, w)[None, :] + np.linspace(0, 40, h)[:, None]  # DN, strong across a window
    lit = np.clip(img.astype(np.float64) * 0.7 + ramp, 0, 255).astype(np.float32)
    plain, ok0 = refine_symmetric(img, start, 15)
    ramped, ok1 = refine_symmetric(lit, start, 15)
    assert ok0.all() and ok1.all()
    assert _rms(ramped - truth) < 0.02
    assert np.abs(ramped - plain).max() < 0.02


def test_corner_too_near_the_border_keeps_its_start(tilted_views):
    _spec, views = tilted_views
    img, _truth = views[0]
    pts = np.array([[3.0, 500.0], [640.0, 2.5], [np.nan, 100.0]])
    out, ok = refine_symmetric(img, pts, 10)
    assert not ok.any()
    np.testing.assert_array_equal(out[:2], pts[:2])


def test_flat_or_straight_edge_window_is_refused():
    flat = np.full((200, 200), 120, np.float32)
    edge = np.where(np.arange(200)[None, :] < 100.3, 40.0, 200.0).repeat(200, axis=0).astype(np.float32)
    pts = np.array([[100.0, 100.0]])
    for img in (flat, edge):
        out, ok = refine_symmetric(img, pts, 10)
        assert not ok[0]
        np.testing.assert_array_equal(out, pts)


def test_charuco_corners_are_refined_too(cam):
    spec = find_target("charuco_9x6_7mm")
    T = pose_from_params(cam, spec, 430, (640, 512), np.deg2rad(30), 0.6, np.deg2rad(5))
    img, truth = render_board(cam, T, spec, rng=np.random.default_rng(3), read_noise_dn=1.0, blur_sigma_px=0.8)
    sym = detect_target(img, spec)
    sub = detect_target(img, spec, refine="subpix")
    assert sym.found and sub.found and len(sym.point_ids) >= 20
    t = truth["corners_px"][sym.point_ids]
    assert _rms(sym.image_points - t) < 0.8 * _rms(sub.image_points - truth["corners_px"][sub.point_ids])
    assert _rms(sym.image_points - t) < 0.03
    # ... and never worse than OpenCV's own ChArUco corners (QA issue 3, defect 2)
    from core.calib.detect import _charuco_detector
    _board, detector = _charuco_detector(spec)
    raw, raw_ids, _m, _i = detector.detectBoard(img)
    raw_err = np.linalg.norm(raw.reshape(-1, 2) - truth["corners_px"][raw_ids.ravel()], axis=1)
    sym_err = np.linalg.norm(sym.image_points - t, axis=1)
    assert _rms(sym.image_points - t) < 0.6 * float(np.sqrt((raw_err ** 2).mean()))
    assert sym_err.max() <= max(raw_err.max(), 0.1)


def test_sixteen_bit_image_is_refined_at_full_depth(tilted_views):
    spec, views = tilted_views
    img, truth = views[1]
    img16 = (img.astype(np.uint16) * 257)
    a = detect_target(img, spec)
    b = detect_target(img16, spec)
    assert b.found
    assert np.abs(a.image_points - b.image_points).max() < 1e-3
    assert _rms(b.image_points - truth) < 0.02


def test_unknown_refine_mode_is_an_error(tilted_views):
    spec, views = tilted_views
    with pytest.raises(ValueError, match="refine"):
        detect_target(views[0][0], spec, refine="bilinear")


def test_start_up_to_0_4_px_off_converges_and_far_starts_are_kept(tilted_views):
    _spec, views = tilted_views
    img, truth = views[2]
    rng = np.random.default_rng(11)
    off = rng.uniform(-0.28, 0.28, truth.shape)             # |offset| <= 0.4 px
    out, ok = refine_symmetric(img, truth + off, 15)
    assert ok.mean() > 0.95
    assert _rms(out[ok] - truth[ok]) < 0.02
    # A start 2 px away (not within the stated 0.5 px) is never moved by more than 0.5 px.
    far = truth + np.array([2.0, 0.0])
    out_far, ok_far = refine_symmetric(img, far, 15)
    assert np.all(np.linalg.norm(out_far - far, axis=1) <= 0.5 + 1e-9)
    np.testing.assert_array_equal(out_far[~ok_far], far[~ok_far])


def _with_laser_line(img: np.ndarray, a: np.ndarray, b: np.ndarray, offset_px: float) -> np.ndarray:
    """A bright 3 px line (200 DN) through a..b, shifted ``offset_px`` sideways."""
    v = (b - a) / np.linalg.norm(b - a)
    n = np.array([-v[1], v[0]])
    p0, p1 = a - 200 * v + offset_px * n, b + 200 * v + offset_px * n
    layer = np.zeros(img.shape[:2], np.float32)
    cv2.line(layer, tuple(np.round(p0 * 16).astype(int)), tuple(np.round(p1 * 16).astype(int)), 1.0, 3,
             cv2.LINE_AA, shift=4)
    layer = cv2.GaussianBlur(layer, (0, 0), 1.0) * 1.6
    return np.clip(img.astype(np.float32) + 200 * layer, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("offset_px", [1.5, 5.0])
def test_laser_line_over_the_board_drops_the_disturbed_corners(tilted_views, offset_px):
    """cornerSubPix follows a laser line 1-5 px beside a corner column (QA issue 3, defect 1);
    those corners are dropped, every kept corner stays accurate and clean views lose nothing."""
    spec, views = tilted_views
    img, truth = views[0]
    clean = detect_target(img, spec)
    assert clean.n_points == spec.n_points and clean.note == ""
    grid = truth.reshape(spec.rows, spec.cols, 2)
    lit = _with_laser_line(img, grid[0, 5], grid[-1, 5], offset_px)
    assert np.abs(detect_target(lit, spec, refine="subpix").image_points[5::spec.cols] - grid[:, 5]).max() > 0.5
    det = detect_target(lit, spec)
    assert det.found and ("disturbed" in det.note or "could not be located" in det.note)
    column = set(range(5, spec.n_points, spec.cols))
    dropped = set(range(spec.n_points)) - set(det.point_ids.tolist())
    assert len(dropped & column) >= spec.rows - 1 and len(dropped - column) <= 2, sorted(dropped)
    err = np.linalg.norm(det.image_points - truth[det.point_ids], axis=1)
    assert err.max() < 0.06


def test_real_photos_with_the_laser_line_calibrate_on_every_view(real_data):
    """The six real photos have a green laser line across the board: with the disturbed corners
    dropped every view fits (before: pose_5 was rejected as an outlier and the RMS was 0.18 px)."""
    from core.calib.detect import detect_files, list_images
    from core.calib.intrinsics import calibrate_intrinsics

    spec = find_target("chessboard_6x8_40mm")
    dets = detect_files(list_images(real_data / "laser_on_chessboard"), spec)
    res = calibrate_intrinsics(dets)
    assert len(res.used) == 6, [v.reason for v in res.rejected]
    assert res.rms_px < 0.12
    # the source repository's own values (independent): fx 514.41, fy 685.93
    assert abs(res.camera.fx - 514.41) / 514.41 < 0.05 and abs(res.camera.fy - 685.93) / 685.93 < 0.05
