"""Coverage map, tilt hints and still-board auto-capture, driven by simulator poses."""
from __future__ import annotations

import numpy as np

from calibration_targets.spec import TargetSpec
from core.calib.coverage import AutoCapture, CoverageMap, guess_focal_px, tilt_of
from core.camera import CameraModel, apply_T
from core.sim.board import pose_from_params, random_board_poses
from core.sim.scenes import make_scene

SPEC = TargetSpec("chessboard", 9, 6, square_mm=20.0)


def cam():
    return CameraModel.from_sensor(8.0, 5.2, (1280, 1024), dist=np.array([-0.2, 0.08, 0, 0, 0]))


def _pts(c, T):
    return c.project(apply_T(T, SPEC.object_points()))


def test_cells_and_corner_hint():
    c = cam()
    cov = CoverageMap(c.size, K=c.K, dist=c.dist)
    T = pose_from_params(c, SPEC, 900, None, 0.0, 0.0, 0.0)  # centred, square-on
    cov.add_view(_pts(c, T), SPEC.object_points())
    covered = cov.covered
    assert covered[5, 6] and not covered[0, 0] and not covered[-1, -1]
    assert 0.05 < cov.fraction_covered() < 0.5
    hints = cov.hints()
    assert hints[0] == "Cover the top-right corner of the image with the board."
    assert any("Tilt the board left" in h for h in hints)
    # a view in the top-right removes that hint
    T2 = pose_from_params(c, SPEC, 900, (1100, 150), 0.0, 0.0, 0.0)
    cov.add_view(_pts(c, T2), SPEC.object_points())
    assert cov.zone_fractions()[0, 2] >= 0.5
    assert "top-right" not in cov.hints()[0]
    # small boards only: ask for a board that fills the field (issue 3: narrow-lens principal point)
    assert any("Bring the board closer" in h for h in cov.hints())
    T3 = pose_from_params(c, SPEC, 220, None, 0.0, 0.0, 0.0)  # the board fills most of the image
    cov.add_view(_pts(c, T3), SPEC.object_points())
    assert cov.views[-1].cells.mean() > 0.5
    assert not any("Bring the board closer" in h for h in cov.hints())


def test_tilt_direction_names_match_geometry():
    c = cam()
    # left edge farther away: rotate about the image-vertical axis so that x < 0 points away
    T = pose_from_params(c, SPEC, 900, None, np.deg2rad(30), np.pi / 2, 0.0)
    pc = apply_T(T, SPEC.object_points())
    left = pc[SPEC.object_points()[:, 0] == 0, 2].mean()
    right = pc[SPEC.object_points()[:, 0] == SPEC.object_points()[:, 0].max(), 2].mean()
    tilt, tx, ty = tilt_of(T)
    assert (left > right) == (tx > 0) and abs(tilt - 30) < 1e-6 and abs(ty) < 1e-6
    cov = CoverageMap(c.size, K=c.K, dist=c.dist)
    cov.add_view(_pts(c, T), SPEC.object_points())
    bins = cov.tilt_bins()
    assert bins == {"left": left > right, "right": left < right, "top": False, "bottom": False}
    assert not any("Tilt the board left" in h for h in cov.hints()) if bins["left"] else True


def test_focal_guess_from_homographies(rng):
    c = cam()
    poses = random_board_poses(c, SPEC, 6, rng, tilt_deg=(20, 45))
    f = guess_focal_px([(SPEC.object_points(), _pts(c, T)) for T in poses], c.size)
    assert f is not None and abs(f - c.fx) / c.fx < 0.1   # distortion and pp offset ignored: rough
    fronto = [pose_from_params(c, SPEC, 800, None, 0.0, 0.0, 0.0)]
    assert guess_focal_px([(SPEC.object_points(), _pts(c, T)) for T in fronto], c.size) is None


def test_auto_capture_on_the_hand_held_scene():
    """Drive AutoCapture with the scene's exact corner truth: one capture per still pose, none
    while moving, none for a repeat of a captured pose."""
    c = CameraModel.from_sensor(25.0, 5.2, (1280, 1024))
    scene = make_scene("board", seed=2, camera=c, n_poses=4, hold_frames=12, move_frames=8, supersample=1)
    cov = CoverageMap(c.size)
    ac = AutoCapture(cov, still_s=0.6)
    captures = []
    for i in range(4 * scene.period):
        T, still, k = scene.pose_at(i)
        pts = c.project(apply_T(T, scene.spec.object_points()))
        d = ac.update(pts, scene.spec.object_points(), i / scene.nominal_fps)
        if d.capture:
            captures.append((i, k, still))
            cov.add_view(pts, scene.spec.object_points())
        if not still:
            assert d.state in ("moving", "captured", "settling")
    assert [k for _, k, _ in captures] == [0, 1, 2, 3]
    assert all(s for *_, s in captures)
    # the held board is captured only after still_s of stillness
    first = captures[0][0]
    assert first / scene.nominal_fps >= 0.6
    # coming back to pose 0 (a loop) is redundant
    ac.reset()
    states = set()
    for i in range(4 * scene.period, 4 * scene.period + scene.hold_frames):
        T, still, k = scene.pose_at(i)
        pts = c.project(apply_T(T, scene.spec.object_points()))
        d = ac.update(pts, scene.spec.object_points(), i / scene.nominal_fps)
        states.add(d.state)
        assert not d.capture
    assert "redundant" in states
    assert ac.update(None, None, 99.0).state == "no board"


def test_auto_capture_rearms_when_a_filling_board_is_tilted_in_place():
    """A board that fills the image and is tilted the other way moves little in the image; it is
    a new view all the same (issue 3: designed poses fill the field)."""
    c = CameraModel.from_sensor(12.0, 5.2, (800, 640), dist=np.array([-0.15, 0.05, 0, 0, 0]))
    spec = TargetSpec("chessboard", 9, 6, square_mm=7.0)
    poses = [pose_from_params(c, spec, 180, None, np.deg2rad(a), 0.0, 0.0) for a in (-25.0, 22.0)]
    pts = [c.project(apply_T(T, spec.object_points())) for T in poses]
    diag = np.hypot(*c.size)
    moved = np.linalg.norm(pts[1] - pts[0], axis=1)
    assert moved.mean() < 0.03 * diag and moved.max() < 0.06 * diag       # little image motion
    cov = CoverageMap(c.size)
    ac = AutoCapture(cov, still_s=0.3)
    caught = []
    for k, p in enumerate(pts):
        for i in range(6):
            d = ac.update(p, spec.object_points(), k + 0.1 * i)
            if d.capture:
                caught.append(k)
                cov.add_view(p, spec.object_points())
    assert caught == [0, 1]
