"""Intrinsics solve against the simulator's known camera: bars, outliers, degenerate sets, verify,
the plausibility gate, undetermined coefficients and the designed pose sets."""
from __future__ import annotations

import json

import numpy as np
import pytest

from calibration_targets.spec import TargetSpec, find_target
from core.calib.camera_file import camera_calibration_dict, save_camera_calibration
from core.calib.coverage import tilt_of
from core.calib.detect import Detection, detect_target
from core.calib.intrinsics import (
    ImplausibleCalibrationError, ViewResult, calibrate_intrinsics, require_plausible, verify_intrinsics,
)
from core.camera import CameraModel, apply_T
from core.errors import CalibrationError, CompatibilityError, InputError
from core.progress import Cancelled, Progress
from core.sim.board import (
    calibration_poses, default_distance_range, fronto_pose, random_board_poses, render_board,
)
from core.sim.scenes import make_scene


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
    assert not res.problems and res.plausible        # a good set passes the plausibility gate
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


def test_single_pulled_corners_are_dropped_and_named(rng):
    """QA issue 3 re-check: corners pulled 0.4-1.7 px by a laser line the detector's screen missed
    (a column of them in a few views) are dropped by the solve, named in a warning, and the result
    is as good as without them; a clean set drops none."""
    cam = wide_cam()
    spec = TargetSpec("chessboard", 9, 6, square_mm=20.0)
    dets = _synthetic(cam, spec, 14, rng, sigma=0.01)
    clean = calibrate_intrinsics(dets, model="standard")
    assert not any("did not fit" in w for w in clean.warnings)
    column = np.arange(4, spec.n_points, spec.cols)            # one column of corners
    for k in (2, 7, 11):
        dets[k].image_points = dets[k].image_points.copy()
        dets[k].image_points[column] += rng.uniform(0.4, 1.7, (len(column), 1)) * np.array([[0.8, 0.6]])
    res = calibrate_intrinsics(dets, model="standard")
    warn = next(w for w in res.warnings if "did not fit" in w)
    assert "v2 (6)" in warn and "v7 (6)" in warn and "v11 (6)" in warn
    assert not res.rejected and res.rms_px < 0.02
    # as good as the same views without the pulled corners (both against the truth)
    for r in (clean, res):
        assert abs(r.camera.fx - cam.fx) / cam.fx < 1e-4
    pp_err = lambda r: float(np.hypot(*(r.camera.K[:2, 2] - cam.K[:2, 2])))   # noqa: E731
    assert pp_err(res) < pp_err(clean) + 0.1
    assert calibrate_intrinsics(dets, model="standard", reject_outliers=False).rms_px > 5 * res.rms_px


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


def _exact(cam, spec, poses, rng, sigma=0.03, layout=None):
    """Detections: the simulator's exact projections + Gaussian noise; ``layout`` = the spec
    whose object points are claimed (a wrong target when it differs from ``spec``)."""
    layout = layout or spec
    return [Detection(True, cam.project(apply_T(T, spec.object_points())) + rng.normal(0, sigma, (spec.n_points, 2)),
                      layout.object_points(), np.arange(spec.n_points), cam.size, name=f"v{k:02d}.png")
            for k, T in enumerate(poses)]


def test_wrong_target_kind_is_implausible_and_not_saved(rng, tmp_path):
    """QA issue 3 (1a): a symmetric grid given for an asymmetric one used to be saved as a
    calibration (RMS 19.8 px, fx +- nan). The result must carry problems and refuse to save."""
    cam = wide_cam()
    true = TargetSpec("acircles", 4, 11, spacing_mm=20.0)
    wrong = TargetSpec("circles", 4, 11, spacing_mm=20.0)
    poses = random_board_poses(cam, true, 8, rng, tilt_deg=(15, 45))
    bad = calibrate_intrinsics(_exact(cam, true, poses, rng, layout=wrong))
    assert bad.rms_px > 1.5                                            # the fit really is wrong
    assert bad.problems and not bad.plausible
    assert "RMS reprojection error" in bad.problems[0] and bad.problems[-1].startswith("Likely cause")
    assert "disagree with the fitted model" in " ".join(bad.problems)
    assert "NOT PLAUSIBLE" in bad.summary()
    with pytest.raises(ImplausibleCalibrationError, match="does not look right.*wrong pattern kind"):
        require_plausible(bad)
    out = tmp_path / "camera.json"
    out.write_text("previous\n")
    with pytest.raises(CalibrationError, match="Not saved"):
        save_camera_calibration(out, camera_calibration_dict(bad, wrong.to_dict()))
    assert out.read_text() == "previous\n"
    save_camera_calibration(out, camera_calibration_dict(bad, wrong.to_dict(), forced=True))
    doc = json.loads(out.read_text())
    assert doc["forced"] is True and doc["problems"] == bad.problems
    # the same views with the right layout: plausible and right against the simulator's truth
    good = calibrate_intrinsics(_exact(cam, true, poses, np.random.default_rng(5)))
    assert not good.problems and abs(good.camera.fx - cam.fx) / cam.fx < 0.002
    assert camera_calibration_dict(good, true.to_dict())["problems"] == []


def test_each_plausibility_check_names_what_is_wrong():
    """The individual checks on hand-made solutions (the real camera: no problem at all)."""
    from core.calib.intrinsics import plausibility_problems

    cam = wide_cam()
    std = {"fx": 1.0, "fy": 1.0, "cx": 0.5, "cy": 0.5}
    views = [ViewResult(f"v{k}", True, 0.05, 54, np.zeros((54, 2)), np.zeros((54, 2)), np.zeros((54, 3)), np.eye(4))
             for k in range(12)]

    def problems(K=None, dist=None, sd=None, rms=0.05, vs=None, found=12):
        c = CameraModel(cam.K if K is None else K, cam.dist if dist is None else dist, cam.size)
        return " | ".join(plausibility_problems(c, rms, sd or std, vs or views, found, 12))

    assert problems() == ""
    K = cam.K.copy()
    K[0, 0] = K[1, 1] = 40 * 1280                            # a 1.4 deg field of view
    assert "field of view of 1.4 deg" in problems(K)
    K = cam.K.copy()
    K[0, 0] = 3 * K[1, 1]
    assert "fx / fy = 3.00" in problems(K)
    K = cam.K.copy()
    K[0, 2] = 1500
    assert "outside the 1280x1024 image" in problems(K)
    assert "do not determine the camera" in problems(sd={**std, "fx": float("nan")})
    assert "do not determine the camera" in problems(sd={**std, "cy": 200.0})
    assert "folds the image" in problems(dist=np.array([-1.5, 0, 0, 0, 0]))
    assert "RMS reprojection error is 2.00 px" in problems(rms=2.0)
    slow = views[:11] + [ViewResult("odd.png", True, 3.0, 54, np.zeros((54, 2)), np.zeros((54, 2)), np.zeros((54, 3)),
                                    np.eye(4))]
    assert "1 of 12 used views disagree" in problems(vs=slow) and "odd.png (3.00 px)" in problems(vs=slow)
    assert "found in only 3 of 12" in problems(rms=0.8, vs=views[:3], found=3)
    assert problems(rms=0.8, vs=views[:3], found=3).endswith("against the print.")


def test_undetermined_k3_is_warned_and_auto_drops_it():
    """QA issue 3 (5): k3 = 18.0 +- 18.8 (truth 0) went without a warning."""
    cam = CameraModel.paper_default()                      # truth: k3 = 0
    spec = find_target("chessboard_12x9_5mm")
    # k3 is pure noise here (~ N(0, sigma)): about 1 seed in 20 gives |k3| > 2 sigma, which the
    # precondition below would report; this seed is one of the other 19.
    rng = np.random.default_rng(11)
    dets = _exact(cam, spec, calibration_poses(cam, spec, 12, rng), rng)
    std = calibrate_intrinsics(dets, model="standard", holdout=False)
    k3, sd = std.camera.dist[4], std.std_intrinsics["k3"]
    assert abs(k3) < 2 * sd                                # precondition: these views cannot tell k3
    assert any("k3" in w and "not determined" in w and "--model radial2-tangential" in w for w in std.warnings)
    auto = calibrate_intrinsics(dets, model="auto", holdout=False)
    assert auto.model == "radial2-tangential" and "k3" in auto.model_note and auto.camera.dist[4] == 0
    assert not any("not determined" in w for w in auto.warnings)
    assert abs(auto.camera.fx - cam.fx) / cam.fx <= 0.0005                     # focal bar vs the truth
    assert np.hypot(*(auto.camera.K[:2, 2] - cam.K[:2, 2])) < 4 * np.hypot(auto.std_intrinsics["cx"],
                                                                          auto.std_intrinsics["cy"])


def test_designed_poses_identify_a_narrow_lens_better(rng):
    """QA issue 3 (2): the 25 mm lens' principal point. Designed poses (board filling the field,
    tilted about both axes) halve the solver's own pp 1-sigma against the random sampler."""
    cam = CameraModel.paper_default()
    spec = find_target("chessboard_12x9_5mm")
    design = calibration_poses(cam, spec, 25, rng)
    tilts = np.array([tilt_of(T) for T in design])
    assert tilts[:, 0].max() >= 40 and tilts[:, 0].min() >= 20 - 1e-6
    for comp in (1, 2):                                    # tilted both ways about both image axes
        assert tilts[:, comp].max() >= 15 and tilts[:, comp].min() <= -15
    uv = [cam.project(apply_T(T, spec.object_points())) for T in design]
    spans = [max(np.ptp(p[:, 0]) / cam.width, np.ptp(p[:, 1]) / cam.height) for p in uv]
    assert min(spans) > 0.6                                # the board fills the field
    old = random_board_poses(cam, spec, 25, rng, tilt_deg=(15, 50), distance_mm=default_distance_range(cam, spec, (0.55, 0.9)))
    res_d = calibrate_intrinsics(_exact(cam, spec, design, rng), model="standard", holdout=False)
    res_o = calibrate_intrinsics(_exact(cam, spec, old, rng), model="standard", holdout=False)
    sd_d = np.hypot(res_d.std_intrinsics["cx"], res_d.std_intrinsics["cy"])
    sd_o = np.hypot(res_o.std_intrinsics["cx"], res_o.std_intrinsics["cy"])
    assert sd_d < 0.75 * sd_o
    assert abs(res_d.camera.fx - cam.fx) / cam.fx <= 0.0005
    assert np.hypot(*(res_d.camera.K[:2, 2] - cam.K[:2, 2])) < 4 * sd_d


def test_board_scene_poses_determine_the_focal_length():
    """QA issue 3 (2): the app's own board scene gave focal errors of 0.08-0.1 % (bar 0.05 %)."""
    scene = make_scene("board")
    rng = np.random.default_rng(3)
    res = calibrate_intrinsics(_exact(scene.camera, scene.spec, scene.poses, rng), model="standard", holdout=False)
    cam = scene.camera
    assert len(scene.poses) >= 15
    assert res.std_intrinsics["fx"] / res.camera.fx < 0.0002          # 1-sigma well under the bar
    assert abs(res.camera.fx - cam.fx) / cam.fx <= 0.0005


def test_bench_counts_the_paper_lens():
    """QA issue 3 (2): the bench verdict left the paper lens' principal point out of the bars."""
    from bench.camera import verdict

    assert verdict(0.01, 0.3, 0.2, 0.03, 25, 0.5) == []
    fails = verdict(0.01, 1.2, 0.9, 0.03, 25, 0.5)
    assert len(fails) == 1 and "principal point error 1.20 px > 0.5 px" in fails[0] and "1-sigma is 0.90 px" in fails[0]
    assert verdict(0.08, 0.1, 0.1, 0.03, 15, 0.5)[0].startswith("focal error 0.0800 %")


def test_verify_skips_unreadable_and_names_failed_views(rng):
    """QA issue 3 (4): an unreadable file (size 0 x 0) failed the size check; a wrong board
    size named no file."""
    cam = wide_cam()
    spec = TargetSpec("chessboard", 9, 6, square_mm=20.0)
    dets = _synthetic(cam, spec, 3, rng)
    unreadable = Detection.failed((0, 0), "broken.png is not a readable image", "broken.png")
    ver = verify_intrinsics(cam, dets + [unreadable])
    assert ver.n_failed == 1 and ver.rms_px < 0.1
    wrong = [Detection.failed(cam.size, "no 10 x 7 chessboard, but ... use --cols 9 --rows 6", f"v{k}.png")
             for k in range(3)]
    with pytest.raises(CalibrationError, match=r"v0\.png: no 10 x 7 chessboard.*--cols 9 --rows 6"):
        verify_intrinsics(cam, wrong + [unreadable])


def test_too_few_used_views_are_a_plausibility_problem(rng):
    """QA issue 3 (defect 6): fewer than MIN_PLAUSIBLE_VIEWS used views make the result
    implausible (the CLI and the file writer refuse it unless forced); one more view passes."""
    from core.calib.intrinsics import MIN_PLAUSIBLE_VIEWS

    cam = wide_cam()
    spec = TargetSpec("chessboard", 9, 6, square_mm=20.0)
    views = _synthetic(cam, spec, MIN_PLAUSIBLE_VIEWS, rng)
    few = calibrate_intrinsics(views[:MIN_PLAUSIBLE_VIEWS - 1])
    assert not few.plausible
    text = " ".join(few.problems)
    assert f"only {MIN_PLAUSIBLE_VIEWS - 1} views of the board were used" in text
    assert f"at least {MIN_PLAUSIBLE_VIEWS} are needed" in text and "Capture 1 or more further views" in text
    with pytest.raises(ImplausibleCalibrationError, match=f"only {MIN_PLAUSIBLE_VIEWS - 1} views"):
        require_plausible(few)
    enough = calibrate_intrinsics(views)
    assert enough.plausible and not any("views of the board were used" in p for p in enough.problems)
