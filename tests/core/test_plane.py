"""Light-plane calibration against the simulator's exact plane, degenerate sets, bad input, the
plane file and ``weldscope calibrate light-plane`` (simulated pairs and the real photos)."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from app.cli import main
from core.camera import CameraModel, make_T, rot_x, rot_y
from core.errors import CalibrationError, CompatibilityError
from core.laser.plane import (LightPlane, PoseObservation, calibration_stripe_params, check_pose_set, fit_light_plane,
                              observe_pose, observe_view, pattern_region_mm)
from core.laser.plane_file import light_plane_dict, load_light_plane, save_light_plane
from core.laser.stripe import extract_stripe
from core.sim.laser_scenes import LightPlaneScene

N_POSES = 4


@pytest.fixture(scope="module")
def scene_views():
    sc = LightPlaneScene(n_poses=N_POSES, seed=3)
    views = [sc.render_pair(k) for k in range(N_POSES)]
    return sc, views


@pytest.fixture(scope="module")
def qa_pose0():
    """Pose 0 of the light-plane scene with seed 0 (QA issue 4: its laser-off image used to give
    100 'line' points on the chessboard's X-corners and passed as a view)."""
    sc = LightPlaneScene(n_poses=1, seed=0)
    return sc, sc.render_pair(0)


def _true_line_px(camera, truth, n, d, samples=20001):
    """The exact laser line of a pose (light plane x board plane), projected: (M, 2) px."""
    T = np.array(truth["T_cam_board"])
    m = T[:3, 2]
    dm = float(m @ T[:3, 3])
    dirn = np.cross(n, m)
    dirn /= np.linalg.norm(dirn)
    p0 = np.linalg.lstsq(np.vstack([n, m]), np.array([d, dm]), rcond=None)[0]
    p0 = p0 + float((T[:3, 3] - p0) @ dirn) * dirn  # the line's point nearest the board origin
    line = p0 + np.linspace(-40, 40, samples)[:, None] * dirn
    return camera.project(line[line[:, 2] > 1.0])


def _angle_deg(a, b):
    return float(np.degrees(np.arccos(min(1.0, abs(float(np.dot(a, b)))))))


@pytest.mark.parametrize("mode", ["pair", "single"])
def test_light_plane_on_simulated_poses(scene_views, mode):
    sc, views = scene_views
    obs = [observe_view(sc.camera, sc.spec, on, off if mode == "pair" else None, name=f"p{k}")[0]
           for k, (off, on, _t) in enumerate(views)]
    fit = fit_light_plane(obs)
    n, d = sc.light_plane
    assert fit.rms_mm <= 0.02 and fit.max_mm < 0.06
    assert _angle_deg(fit.plane.normal, n) < 0.05
    assert abs(fit.plane.distance_mm - d) < 0.05
    # the recovered board poses agree with the truth
    for o, (_off, _on, t) in zip(obs, views):
        assert np.linalg.norm(o.T_cam_board[:3, 3] - np.array(t["T_cam_board"])[:3, 3]) < 0.05
    assert abs(fit.triangulation_deg - 45) < 15 and not fit.warnings


def _synthetic_obs(plane: LightPlane, board_Ts, n=200, noise=0.002, rng=None):
    """Observations whose points are exactly plane x board-plane lines (+ noise)."""
    rng = rng or np.random.default_rng(0)
    out = []
    for k, T in enumerate(board_Ts):
        m = T[:3, 2]
        dm = float(m @ T[:3, 3])
        dirn = np.cross(plane.normal, m)
        dirn /= np.linalg.norm(dirn)
        # a point on both planes
        A = np.vstack([plane.normal, m, dirn])
        p0 = np.linalg.solve(A, [plane.distance_mm, dm, 0.0])
        s = np.linspace(-8, 8, n)
        pts = p0 + s[:, None] * dirn + rng.normal(0, noise, (n, 3))
        out.append(PoseObservation(f"s{k}", T, 0.05, np.zeros((0, 2)), np.zeros((n, 2)), pts, n))
    return out


def _plane():
    n = np.array([0.0, -np.sin(np.pi / 4), np.cos(np.pi / 4)])
    return LightPlane(n, float(n @ [0, 0, 150.0]))


def test_alike_poses_are_rejected():
    pl = _plane()
    T = make_T(rot_x(0.3), [0, 0, 150.0])
    obs = _synthetic_obs(pl, [T, T @ make_T(np.eye(3), [0.0, 0.0, 0.0]), T])  # the same pose three times
    with pytest.raises(CalibrationError, match="too alike"):
        fit_light_plane(obs)
    # the board slid within its own plane only: the lines coincide as well
    T2 = T @ make_T(np.eye(3), [4.0, 3.0, 0.0])
    with pytest.raises(CalibrationError, match="almost on one line"):
        check_pose_set(_synthetic_obs(pl, [T, T2]))
    with pytest.raises(CalibrationError, match="at least 2"):
        fit_light_plane(_synthetic_obs(pl, [T]))


def test_parallel_boards_warn_but_fit():
    pl = _plane()
    Ts = [make_T(rot_x(0.4), [0, 0, 140.0 + 10 * k]) for k in range(3)]  # translated along z: parallel boards
    fit = fit_light_plane(_synthetic_obs(pl, Ts))
    assert any("nearly parallel" in w for w in fit.warnings)
    assert _angle_deg(fit.plane.normal, pl.normal) < 0.05


def test_robust_to_outliers():
    pl = _plane()
    rng = np.random.default_rng(1)
    Ts = [make_T(rot_x(0.4) @ rot_y(a), [0, 0, 145.0 + 5 * k]) for k, a in enumerate((-0.3, 0.0, 0.35, 0.6))]
    obs = _synthetic_obs(pl, Ts, rng=rng)
    for o in obs[:2]:  # reflections: a fifth of two poses' points 0.5-3 mm off the plane
        bad = rng.random(o.n_points) < 0.2
        o.points_cam[bad] += pl.normal * rng.uniform(0.5, 3.0, bad.sum())[:, None]
    fit = fit_light_plane(obs)
    assert _angle_deg(fit.plane.normal, pl.normal) < 0.02 and abs(fit.plane.distance_mm - pl.distance_mm) < 0.01
    assert fit.rms_mm < 0.005 and fit.n_inliers < fit.n_points


def test_no_stripe_and_stripe_outside_board(scene_views):
    sc, views = scene_views
    off, on, truth = views[0]
    from core.calib.detect import detect_target

    det = detect_target(off, sc.spec)
    assert det.found
    with pytest.raises(CalibrationError, match="no laser line"):
        observe_pose(sc.camera, "p0", det.image_points, det.object_points, pattern_region_mm(sc.spec), np.zeros((0, 2)))
    corner = np.column_stack([np.arange(5, 60.0), np.full(55, 5.0)])  # a line in the image corner, off the board
    with pytest.raises(CalibrationError, match="does not cross the board"):
        observe_pose(sc.camera, "p0", det.image_points, det.object_points, pattern_region_mm(sc.spec), corner)
    with pytest.raises(CalibrationError, match="no laser line"):
        observe_view(sc.camera, sc.spec, off, None, name="p0")  # laser-off image only: no line


def _camera_json(path, cam: CameraModel):
    path.write_text(json.dumps({"schema_version": 1, "kind": "camera_intrinsics", **cam.to_dict()}))
    return path


def _sim_target_json(path, spec):
    path.write_text(json.dumps(spec.to_dict()))
    return path


def test_cli_pairs_and_bad_input(scene_views, tmp_path, capsys):
    sc, views = scene_views
    img_dir = tmp_path / "imgs"
    img_dir.mkdir()
    for k, (off, on, _t) in enumerate(views):
        cv2.imwrite(str(img_dir / f"pose{k}_board.png"), off)
        cv2.imwrite(str(img_dir / f"pose{k}_laser.png"), on)
    cam_json = _camera_json(tmp_path / "camera.json", sc.camera)
    tgt = _sim_target_json(tmp_path / "target.json", sc.spec)
    out = tmp_path / "plane.json"
    args = ["calibrate", "light-plane", "--camera", str(cam_json), "--images", str(img_dir), "--target", str(tgt),
            "--out", str(out)]
    assert main(args + ["--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["residuals"]["rms_mm"] <= 0.02 and len(res["residuals"]["per_pose"]) == N_POSES
    lp = load_light_plane(out, camera=sc.camera)
    n, d = sc.light_plane
    assert _angle_deg(lp.plane.normal, n) < 0.05 and abs(lp.plane.distance_mm - d) < 0.05
    before = out.read_bytes()

    # images without a line: clear message, the existing plane file is untouched
    dark = tmp_path / "dark"
    dark.mkdir()
    for k, (off, _on, _t) in enumerate(views[:3]):
        cv2.imwrite(str(dark / f"pose{k}.png"), off)
    assert main(["calibrate", "light-plane", "--camera", str(cam_json), "--images", str(dark), "--target", str(tgt),
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "no laser line in pose0" in err and "nothing was written" in err
    assert "pose0: pose0" not in err  # the view's name once per message
    assert out.read_bytes() == before

    # laser-off images without their laser-on partners: the message says so
    unpaired = tmp_path / "unpaired"
    unpaired.mkdir()
    for k, (off, _on, _t) in enumerate(views[:2]):
        cv2.imwrite(str(unpaired / f"pose{k}_board.png"), off)
    assert main(["calibrate", "light-plane", "--camera", str(cam_json), "--images", str(unpaired), "--target", str(tgt),
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "pose0_board.png: no pose0_laser image" in err and "pose1_board.png" in err and "nothing was written" in err
    assert out.read_bytes() == before

    # a camera calibration of another resolution
    other = _camera_json(tmp_path / "other.json", CameraModel.from_sensor(size=(640, 512)))
    assert main(["calibrate", "light-plane", "--camera", str(other), "--images", str(img_dir), "--target", str(tgt),
                 "--out", str(out)]) == 2
    assert "640x512" in capsys.readouterr().err and out.read_bytes() == before


def test_plane_file_checks_the_camera(tmp_path):
    pl = _plane()
    Ts = [make_T(rot_x(0.4) @ rot_y(a), [0, 0, 145.0 + 5 * k]) for k, a in enumerate((-0.3, 0.2, 0.5))]
    obs = _synthetic_obs(pl, Ts)
    fit = fit_light_plane(obs)
    cam = CameraModel.paper_default()
    p = save_light_plane(tmp_path / "plane.json", light_plane_dict(fit, cam, obs))
    lp = load_light_plane(p, camera=cam)
    assert np.allclose(lp.plane.normal, fit.plane.normal) and lp.rms_mm == pytest.approx(fit.rms_mm)
    other_id = CameraModel(cam.K, cam.dist, cam.size, "other-cam")
    with pytest.raises(CompatibilityError, match="other-cam"):
        load_light_plane(p, camera=other_id)
    recal = CameraModel(cam.K * np.array([[1.02, 1, 1], [1, 1.02, 1], [1, 1, 1]]), cam.dist, cam.size, cam.camera_id)
    with pytest.raises(CompatibilityError, match="Recalibrate the light plane"):
        load_light_plane(p, camera=recal)
    d = json.loads(p.read_text())
    d["schema_version"] = 7
    (tmp_path / "v7.json").write_text(json.dumps(d))
    with pytest.raises(CompatibilityError, match="schema_version 7"):
        load_light_plane(tmp_path / "v7.json")


def test_cli_on_real_photos(real_data, tmp_path, capsys):
    """The six real photos (single images, green line, 6x8 x 40 mm board, the repository's intrinsics)."""
    cam = CameraModel(np.array([[514.41, 0, 329.84], [0, 685.93, 237.71], [0, 0, 1]]),
                      [-0.3504, 0.1584, 0.000735, -0.000231, 0.0], (640, 480), "light-stripe-calibration")
    cam_json = _camera_json(tmp_path / "camera.json", cam)
    out = tmp_path / "plane.json"
    assert main(["calibrate", "light-plane", "--camera", str(cam_json), "--images",
                 str(real_data / "laser_on_chessboard"), "--target", "chessboard_6x8_40mm", "--out", str(out),
                 "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    r = res["residuals"]
    assert len(r["per_pose"]) == 6 and not res["failed"]
    # measured on these photos: RMS 0.28 mm, max 0.83 mm (board 530-770 mm away, ~1.2 mm per pixel)
    assert r["rms_mm"] < 0.4 and r["max_mm"] < 1.0 and r["n_inliers"] > 0.8 * r["n_points"]
    # the laser sits ~40 mm beside the camera: a grazing triangulation angle is reported
    assert res["conditioning"]["triangulation_deg"] < 10 and any("grazing" in w for w in res["warnings"])


def test_stripe_on_single_board_images_has_few_false_points(scene_views, qa_pose0):
    """Board and line in one image: the detector's unflagged points lie on the exact line (the
    chessboard's X-corners and the line's entries into dark squares used to give ~10 % points
    more than 1 px off); the automatic orientation follows the line's angle."""
    from scipy.spatial import cKDTree

    sc, views = scene_views
    cases = [(sc, on, t) for _off, on, t in views] + [(qa_pose0[0], qa_pose0[1][1], qa_pose0[1][2])]
    n_ok = n_false = 0
    for scene, on, truth in cases:
        n, d = scene.light_plane
        line = _true_line_px(scene.camera, truth, n, d)
        p = extract_stripe(on, calibration_stripe_params())
        dist, _ = cKDTree(line).query(p.uv)
        ok = p.flags == 0
        n_ok += int(ok.sum())
        n_false += int((ok & (dist > 1.0)).sum())
        assert int((ok & (dist <= 1.0)).sum()) >= 100
        inside = (line[:, 0] >= 0) & (line[:, 0] < 1280) & (line[:, 1] >= 0) & (line[:, 1] < 1024)
        du, dv = np.ptp(line[inside], axis=0)
        assert p.orientation == ("horizontal" if du >= dv else "vertical")
    assert n_false <= 0.01 * n_ok, (n_false, n_ok)


def test_board_only_image_is_not_a_laser_line(qa_pose0):
    sc, (off, _on, _t) = qa_pose0
    assert len(extract_stripe(off, calibration_stripe_params())) == 0
    with pytest.raises(CalibrationError, match="no laser line in p0"):
        observe_view(sc.camera, sc.spec, off, None, name="p0")


def test_points_that_are_not_one_straight_line_are_refused(scene_views):
    sc, views = scene_views
    off, _on, _t = views[0]
    from core.calib.detect import detect_target

    det = detect_target(off, sc.spec)
    rng = np.random.default_rng(3)
    # bright specks spread over the board (texture, reflections): inside the board, not a line
    lo, hi = det.image_points.min(axis=0), det.image_points.max(axis=0)
    specks = lo + rng.random((200, 2)) * (hi - lo)
    with pytest.raises(CalibrationError, match="no laser line in p0.*straight line"):
        observe_pose(sc.camera, "p0", det.image_points, det.object_points, pattern_region_mm(sc.spec), specks)


def test_pose_whose_line_is_off_the_plane_is_left_out():
    pl = _plane()
    rng = np.random.default_rng(4)
    Ts = [make_T(rot_x(0.4) @ rot_y(a), [0, 0, 145.0 + 5 * k]) for k, a in enumerate((-0.3, 0.0, 0.35, 0.6))]
    obs = _synthetic_obs(pl, Ts, rng=rng)
    bad = _synthetic_obs(LightPlane(pl.normal, pl.distance_mm + 1.5), [make_T(rot_x(0.2) @ rot_y(0.2), [0, 0, 150.0])],
                         rng=rng)[0]
    bad.name = "moved"
    fit = fit_light_plane(obs + [bad])
    assert set(fit.rejected) == {"moved"} and "only 0 of 200" in fit.rejected["moved"]
    assert len(fit.per_pose) == 4 and any("moved" in w for w in fit.warnings)
    assert _angle_deg(fit.plane.normal, pl.normal) < 0.02 and abs(fit.plane.distance_mm - pl.distance_mm) < 0.01
    doc = light_plane_dict(fit, CameraModel.paper_default(), obs + [bad])
    assert [p["name"] for p in doc["poses"]] == ["s0", "s1", "s2", "s3"] and "moved" in doc["rejected_poses"]


def test_wrong_board_size_hint_names_the_whole_board(qa_pose0):
    """--cols 7 --rows 5 on the 9 x 6 board: the hint names 9 x 6 (it used to name a 6 x 4 sub-board)."""
    import dataclasses

    import cv2 as _cv2

    from core.calib.detect import diagnose_chessboard

    sc, (off, _on, _t) = qa_pose0
    grey = off if off.ndim == 2 else _cv2.cvtColor(off, _cv2.COLOR_BGR2GRAY)
    msg = diagnose_chessboard(grey, dataclasses.replace(sc.spec, cols=7, rows=5))
    assert "9 x 6 inner corners" in msg and "--cols 9 --rows 6" in msg
    msg = diagnose_chessboard(grey, dataclasses.replace(sc.spec, cols=5, rows=8))  # rows > cols: same orientation
    assert "--cols 6 --rows 9" in msg
