"""Circle-grid finder (core.calib.circle_grid, QA issue 3 defect 4, used by core.calib.detect):
finds clean views the earlier search missed, in the same point order, against the simulator's truth."""
from __future__ import annotations

import numpy as np
import pytest

from calibration_targets.spec import find_target
from core.calib.circle_bias import circle_centre_bias_px
from core.calib.circle_grid import find_circle_grid, refine_centres
import cv2

from core.calib.detect import _handedness, _origin_near_top_left, blob_detector_for, detect_target, to_gray8
from core.camera import CameraModel
from core.sim.board import calibration_poses, render_board


def _cam() -> CameraModel:
    return CameraModel.from_sensor(8.0, 5.2, (1280, 1024), dist=np.array([-0.22, 0.09, 0.0004, -0.0003, 0.0]),
                                   principal_offset_px=(6.5, -4.0))


def _render(spec, n, seed):
    cam = _cam()
    rng = np.random.default_rng(seed)
    out = []
    for T in calibration_poses(cam, spec, n, rng):
        img, tr = render_board(cam, T, spec, rng=rng, read_noise_dn=1.5, blur_sigma_px=0.8, background="room",
                               hand=True, light_gradient=0.3, light_angle_rad=float(rng.uniform(0, 6.28)))
        # where a blob centroid should be: the projected centre plus the perspective bias
        expected = tr["corners_px"] + circle_centre_bias_px(cam.K, cam.dist, T, spec.object_points(),
                                                            spec.dot_diameter_mm / 2)
        out.append((img, expected))
    return out


def _old_finder(img, spec):
    """The circle-grid search ``detect_target`` used before ``find_circle_grid``: findCirclesGrid with
    the project's blob detector, then with CLUSTERING; same point order. None when not found."""
    grey = to_gray8(img)
    flags = cv2.CALIB_CB_ASYMMETRIC_GRID if spec.kind == "acircles" else cv2.CALIB_CB_SYMMETRIC_GRID
    det = blob_detector_for((grey.shape[1], grey.shape[0]), spec)
    ok, c = cv2.findCirclesGrid(grey, spec.pattern_size, flags=flags, blobDetector=det)
    if not ok:
        ok, c = cv2.findCirclesGrid(grey, spec.pattern_size, flags=flags | cv2.CALIB_CB_CLUSTERING, blobDetector=det)
    if not ok or c is None:
        return None
    pts = c.reshape(-1, 2).astype(np.float64)
    if spec.kind == "circles":
        g = pts.reshape(spec.rows, spec.cols, 2)
        pts = _origin_near_top_left(g[:, ::-1] if _handedness(g) < 0 else g)
    return pts


@pytest.fixture(scope="module")
def acircle_views():
    """6 clean 1280x1024 views of OpenCV's asymmetric grid, whole grid in view, in a cluttered room."""
    spec = find_target("acircles_4x11_20mm")
    return spec, _render(spec, 6, 1)


def test_finds_the_views_the_old_detector_missed(acircle_views):
    spec, views = acircle_views
    old = [_old_finder(img, spec) is not None for img, _ in views]
    assert sum(not f for f in old) >= 2                       # precondition: the old finder misses some
    assert all(detect_target(img, spec).found for img, _ in views)   # detect_target uses the new one
    for img, expected in views:
        pts = find_circle_grid(to_gray8(img), spec)
        assert pts is not None and pts.shape == (spec.n_points, 2)
        err = np.linalg.norm(pts - expected, axis=1)
        assert err.max() < 0.1                                 # right dots, in spec order, sub-pixel


def test_same_points_and_order_as_detect_where_it_finds(acircle_views):
    spec, views = acircle_views
    compared = 0
    for img, _ in views:
        old = _old_finder(img, spec)
        if old is not None:
            raw = find_circle_grid(to_gray8(img), spec, refine=False)
            assert np.array_equal(raw, old)
            compared += 1
    assert compared >= 2


def test_symmetric_grid_order_matches_detect():
    spec = find_target("circles_7x6_10mm")
    views = _render(spec, 2, 4)
    for img, expected in views:
        old = _old_finder(img, spec)
        pts = find_circle_grid(to_gray8(img), spec, refine=False)
        assert old is not None and np.array_equal(pts, old)
        refined = find_circle_grid(to_gray8(img), spec)
        # half-turn ambiguous: compare with the truth in whichever direction fits
        err = min(np.abs(refined - expected).max(), np.abs(refined - expected[::-1]).max())
        assert err < 0.1


def test_refined_centres_beat_blob_centroids(acircle_views):
    spec, views = acircle_views
    e_blob, e_ref = [], []
    for img, expected in views:
        grey = to_gray8(img)
        raw = find_circle_grid(grey, spec, refine=False)
        ref, ok = refine_centres(grey, raw)
        assert ok.mean() > 0.9
        e_blob.append(np.linalg.norm(raw - expected, axis=1))
        e_ref.append(np.linalg.norm(ref - expected, axis=1))
    rb, rr = (float(np.sqrt((np.concatenate(e) ** 2).mean())) for e in (e_blob, e_ref))
    assert rr < 0.02 and rr < 0.6 * rb


def test_no_grid_in_a_chessboard_view():
    cam = _cam()
    board = find_target("chessboard_12x9_15mm")
    T = calibration_poses(cam, board, 1, np.random.default_rng(0))[0]
    img, _ = render_board(cam, T, board, rng=np.random.default_rng(0), background="room", hand=True)
    for name in ("acircles_4x11_20mm", "circles_7x6_10mm"):
        assert find_circle_grid(to_gray8(img), find_target(name)) is None
