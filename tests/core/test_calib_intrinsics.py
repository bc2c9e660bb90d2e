"""Intrinsics solve against the simulator's known camera: bars, outliers, degenerate sets, verify."""
from __future__ import annotations

import numpy as np
import pytest

from calibration_targets.spec import TargetSpec, find_target
from core.calib.detect import Detection, detect_target
from core.calib.intrinsics import calibrate_intrinsics, verify_intrinsics
from core.camera import CameraModel, apply_T
from core.errors import CalibrationError, CompatibilityError, InputError
from core.progress import Cancelled, Progress
from core.sim.board import default_distance_range, fronto_pose, random_board_poses, render_board


def wide_cam() -> CameraModel:
    return CameraModel.from_sensor(8.0, 5.2, (1280, 1024), dist=np.array([-0.22, 0.09, 0.0004, -0.0003, -0.02]),
                                   principal_offset_px=(6.5, -4.0), camera_id="sim-wide")


@pytest.fixture(scope="module")
def rendered_set():
    """16 rendered 1280x1024 views (noise 2 DN, blur 0.8 px, cluttered room), detected."""
    cam = wide_cam()
    spec = find_target("chessboard_12x9_15mm")
    rng = np.random.default_rng(7)
    poses = random_board_poses(cam, spec, 16, rng, tilt_deg=(15, 50), distance_mm=default_distance_range(cam, spec, (0.55, 0.9)))
    dets = []
    for k, T in enumerate(poses):
        img, _ = render_board(cam, T, spec, rng=rng, read_noise_dn=2.0, blur_sigma_px=0.8, background="room", hand=True,
                              supersample=1)
        dets.append(detect_target(img, spec, name=f"view{k:02d}.png"))
    return cam, spec, dets


def test_bars_on_rendered_views(rendered_set):
    cam, spec, dets = rendered_set
    assert all(d.found for d in dets)
    res = calibrate_intrinsics(dets[:15], model="standard")
    K = res.camera.K
    assert abs(K[0, 0] - cam.fx) / cam.fx <= 0.0005        # focal <= 0.05 %
    assert abs(K[1, 1] - cam.fy) / cam.fy <= 0.0005
    assert np.hypot(K[0, 2] - cam.K[0, 2], K[1, 2] - cam.K[1, 2]) <= 0.5
    assert res.rms_px <= 0.1
    assert res.holdout_rms_px is not None and res.rms_px <= res.holdout_rms_px < 2 * res.rms_px
    # the stated uncertainty covers the true error (4 sigma)
    assert abs(K[0, 0] - cam.fx) < 4 * res.std_intrinsics["fx"] + 1e-9
    assert set(res.std_intrinsics) == {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"}
    assert len(res.per_view_rms_px) == 15 and not res.rejected
    # Verify on the held-back view without re-solving: error of the order of the fit
    ver = verify_intrinsics(res.camera, dets[15:])
    assert ver.rms_px < 0.1
    wrong = CameraModel(K, res.camera.dist + [0.02, 0, 0, 0, 0], cam.size)  # k1 off by 0.02: ~4 px at the corners
    assert verify_intrinsics(wrong, dets[15:]).rms_px > 3 * ver.rms_px


def _synthetic(cam, spec, n, rng, sigma=0.05, tilt=(15, 45), names=None):
    poses = random_board_poses(cam, spec, n, rng, tilt_deg=tilt)
    dets = []
    for k, T in enumerate(poses):
        uv = cam.project(apply_T(T, spec.object_points())) + rng.normal(0, sigma, (spec.n_points, 2))
        dets.append(Detection(True, uv, spec.object_points(), np.arange(spec.n_points), cam.size, name=f"v{k}"))
    return dets


def test_outlier_view_is_rejected_and_named(rng):
    cam = wide_cam()
    spec = TargetSpec("chessboard", 9, 6, square_mm=20.0)
    dets = _synthetic(cam, spec, 14, rng)
    dets[5].image_points = dets[5].image_points + rng.normal(0, 1.5, dets[5].image_points.shape)  # smeared view
    res = calibrate_intrinsics(dets, model="standard")
    assert [v.name for v in res.rejected] == ["v5"]
    assert "outlier" in res.rejected[0].reason
    assert res.rms_px < 0.1
    keep = calibrate_intrinsics(dets, model="standard", reject_outliers=False)
    assert keep.rms_px > 3 * res.rms_px and not keep.rejected


def test_degenerate_sets_say_what_to_do(rng):
    cam = wide_cam()
    spec = TargetSpec("chessboard", 9, 6, square_mm=20.0)
    fronto = []
    for k, c in enumerate([(400, 300), (800, 300), (640, 512), (400, 700), (850, 700)]):
        T = fronto_pose(cam, spec, 700 + 40 * k, c)
        uv = cam.project(apply_T(T, spec.object_points())) + rng.normal(0, 0.05, (54, 2))
        fronto.append(Detection(True, uv, spec.object_points(), np.arange(54), cam.size, name=f"f{k}"))
    with pytest.raises(CalibrationError, match="tilted"):
        calibrate_intrinsics(fronto)
    two = _synthetic(cam, spec, 2, rng)
    failed = Detection.failed(cam.size, "no chessboard found", "dark.png")
    with pytest.raises(CalibrationError, match=r"only 2 of 3 views.*dark\.png"):
        calibrate_intrinsics(two + [failed])
    mixed = _synthetic(cam, spec, 4, rng)
    mixed[2].image_size = (640, 512)
    with pytest.raises(InputError, match="640x512"):
        calibrate_intrinsics(mixed)


def test_auto_model_and_cancel(rng):
    cam = wide_cam()
    spec = TargetSpec("chessboard", 9, 6, square_mm=20.0)
    few = _synthetic(cam, spec, 6, rng)
    res = calibrate_intrinsics(few, model="auto")
    assert res.model == "radial2" and res.camera.dist[2:].tolist() == [0, 0, 0]
    assert any("Only 6 views" in w for w in res.warnings)
    p = Progress()
    p.cancel()
    with pytest.raises(Cancelled):
        calibrate_intrinsics(few, progress=p)


def test_verify_rejects_other_image_size(rng):
    cam = wide_cam()
    spec = TargetSpec("chessboard", 9, 6, square_mm=20.0)
    dets = _synthetic(cam, spec, 2, rng)
    small = CameraModel(cam.K, cam.dist, (640, 512))
    with pytest.raises(CompatibilityError, match="1280x1024.*640x512"):
        verify_intrinsics(small, dets)
