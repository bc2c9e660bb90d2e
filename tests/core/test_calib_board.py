"""Simulated boards: exact truth, area-filtered edges, poses in view, the hand-held board scene."""
from __future__ import annotations

import json

import numpy as np
import pytest

from calibration_targets.spec import TargetSpec, find_target
from core.camera import CameraModel, apply_T
from core.sim.board import (
    board_corners_px, fronto_pose, pose_from_params, pose_in_view, random_board_poses, render_board,
)
from core.sim.scenes import make_scene


@pytest.fixture
def small_cam():
    return CameraModel.from_sensor(8.0, 5.2, (640, 512), dist=np.array([-0.2, 0.08, 0.0003, -0.0002, 0.0]))


def test_truth_is_the_projection_of_object_points(small_cam):
    spec = TargetSpec("chessboard", 9, 6, square_mm=10.0)
    T = pose_from_params(small_cam, spec, 400.0, (330, 250), np.deg2rad(30), 0.7, 0.2)
    img, truth = render_board(small_cam, T, spec)
    # independent: pinhole + OpenCV distortion by hand
    p = apply_T(T, spec.object_points())
    x, y = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
    k1, k2, p1, p2, k3 = small_cam.dist
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    K = small_cam.K
    uv = np.column_stack([K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]])
    assert np.allclose(truth["corners_px"], uv, atol=1e-6)
    assert truth["in_view"] and img.dtype == np.uint8 and img.shape == (512, 640)
    assert np.allclose(truth["T_cam_board"], T)


def test_edges_are_area_integrated_at_subpixel_position(small_cam):
    """Fronto-parallel, no distortion, noiseless: a pixel straddling a vertical edge holds the
    exact area fraction of white, whatever the supersampling."""
    cam = CameraModel.from_sensor(8.0, 5.2, (640, 512))
    spec = TargetSpec("chessboard", 9, 6, square_mm=10.0)
    T = fronto_pose(cam, spec, 700.0)
    u_edge = board_corners_px(cam, T, spec)[0]  # first inner corner; the edge x = 0 runs through it
    for ss in (1, 2):
        img, _ = render_board(cam, T, spec, supersample=ss, rng=None)
        row = int(round(u_edge[1])) - 5            # inside the top-left (black) square row; to the right: white
        col = int(np.floor(u_edge[0] + 0.5))       # the pixel containing the edge
        frac_white = (col + 0.5) - u_edge[0]       # part of the pixel right of the edge
        lo = float(np.median(img[row, col - 8:col - 3]))
        hi = float(np.median(img[row, col + 3:col + 8]))
        expected = lo + frac_white * (hi - lo)
        assert abs(float(img[row, col]) - expected) <= 1.0, (ss, img[row, col - 2:col + 3], expected)


def test_random_poses_stay_in_view(small_cam, rng):
    spec = find_target("chessboard_9x6_20mm")
    poses = random_board_poses(small_cam, spec, 12, rng, tilt_deg=(20, 40))
    assert len(poses) == 12
    for T in poses:
        assert pose_in_view(small_cam, spec, T)
        tilt = np.degrees(np.arccos(T[2, 2]))
        assert 20 - 1e-6 <= tilt <= 40 + 1e-6
        uv = board_corners_px(small_cam, T, spec)
        assert uv.min() >= 0 and uv[:, 0].max() <= 639 and uv[:, 1].max() <= 511
    with pytest.raises(ValueError):
        random_board_poses(small_cam, spec, 2, rng, distance_mm=(50, 60), max_tries=200)


def test_board_scene_holds_and_moves():
    cam = CameraModel.from_sensor(25.0, 5.2, (640, 512))
    scene = make_scene("board", seed=3, camera=cam, n_poses=3, hold_frames=4, move_frames=3, supersample=1)
    assert scene.name == "board" and scene.nominal_fps > 0
    f0, f1, f4 = scene.render(0), scene.render(1), scene.render(4)
    t0, t1, t4 = (f.meta["truth"] for f in (f0, f1, f4))
    json.dumps(f0.meta)  # frame metadata stays JSON-serialisable
    assert t0["still"] and t1["still"] and t0["pose_index"] == 0
    assert not t4["still"] and t4["pose_index"] is None
    c0, c1, c4 = (np.array(t["corners_px"]) for t in (t0, t1, t4))
    assert np.abs(c0 - c1).max() < 0.5            # tremor only while held
    assert np.abs(c0 - c4).max() > 2.0            # moving between poses
    t7 = scene.render(7).meta["truth"]
    assert t7["still"] and t7["pose_index"] == 1
    assert f0.image.shape == (512, 640) and f0.t_s == 0.0 and scene.render(5).t_s == pytest.approx(5 / scene.nominal_fps)


@pytest.mark.parametrize("name", ["board", "board_charuco", "board_acircles"])
def test_default_recording_holds_enough_still_poses(name):
    """QA issue 3 (6): `weldscope sim board` recorded 100 frames = 5 still poses by default.
    The sim command records the scene's ``n_frames`` (at most 500): that must hold >= 15 poses
    the board is held still long enough to be auto-captured (0.6 s)."""
    scene = make_scene(name)
    n = min(getattr(scene, "n_frames", None) or 100, 500)     # the rule of app/commands/sim.py
    still: dict[int, int] = {}
    for i in range(n):
        _T, is_still, k = scene.pose_at(i)
        if is_still:
            still[k] = still.get(k, 0) + 1
    long_enough = [k for k, c in still.items() if c / scene.nominal_fps >= 0.6]
    assert len(long_enough) >= 15 and len(set(long_enough)) == len(long_enough)
    cam = scene.camera
    for T in scene.poses:                                      # every pose fully in view
        assert pose_in_view(cam, scene.spec, T)
