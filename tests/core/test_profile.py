"""Profile reconstruction, the sensor frame, groove widths on the standard concave workpiece and
``weldscope profile``."""
from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import pytest

from app.cli import main
from core.camera import CameraModel, apply_T, invert_T
from core.laser.plane import LightPlane, PlaneFit
from core.laser.plane_file import light_plane_dict, save_light_plane
from core.laser.profile import fit_circle, measure_grooves, nearest_groove, reconstruct_profile, sensor_frame
from core.laser.stripe import extract_stripe
from core.sim.laser_scenes import ConcaveScene, ConcaveWorkpiece


@pytest.fixture(scope="module")
def concave():
    # grooves 3, 9 and 15 mm, one frame each (speckle, noise and blur as the default cell)
    work = ConcaveWorkpiece(widths_mm=(3.0, 9.0, 15.0), length_mm=8.0)
    sc = ConcaveScene(work=work, frames_per_groove=1, seed=2)
    return sc, [sc.render(i) for i in range(3)]


def _true_plane(sc):
    n, d = sc.rig.light_plane_cam()
    return LightPlane(n, d)


def test_sensor_frame_matches_the_rig(concave):
    sc, _ = concave
    T = sensor_frame(_true_plane(sc))
    assert np.allclose(T, sc.rig.T_cam_sensor, atol=1e-9)


def test_profile_points_lie_on_the_true_surface(concave):
    sc, frames = concave
    pl = _true_plane(sc)
    fr = frames[1]
    prof = reconstruct_profile(sc.camera, pl, extract_stripe(fr.image))
    assert len(prof) > 1200
    assert np.abs(prof.points_sensor[:, 1]).max() < 1e-9  # in the plane
    T_ws = np.array(fr.meta["T_work_sensor"])
    pw = apply_T(T_ws, prof.points_sensor)
    dz = pw[:, 2] - sc.work.height(pw[:, 0])
    assert np.sqrt(np.mean(dz**2)) < 0.01  # mm (pixel footprint ~0.03 mm)


def test_groove_widths_on_the_concave_workpiece(concave):
    sc, frames = concave
    pl = _true_plane(sc)
    for fr in frames:
        prof = reconstruct_profile(sc.camera, pl, extract_stripe(fr.image))
        g = nearest_groove(measure_grooves(prof.x_mm, prof.z_mm), 0.0)
        t = fr.meta["truth"]
        assert g is not None
        assert abs(g.width_mm - t["width_mm"]) <= 0.03, (t["width_mm"], g.width_mm)
        assert abs(g.radius_mm - t["radius_mm"]) < 0.03 and abs(g.depth_mm - t["depth_mm"]) < 0.03


def test_circle_fit_and_groove_geometry_analytic():
    rng = np.random.default_rng(0)
    x = np.linspace(-10, 10, 2001)
    w = ConcaveWorkpiece(widths_mm=(6.0,), centres_mm=(1.5,), depth_ratio=0.3)
    z0 = w.height(x) + rng.normal(0, 0.002, x.size)
    a = 0.02  # the profile seen tilted by 0.02 rad and offset: width and depth are unchanged
    xr, zr = np.cos(a) * x - np.sin(a) * z0, np.sin(a) * x + np.cos(a) * z0 + 0.3
    gs = measure_grooves(xr, zr)
    assert len(gs) == 1
    g = gs[0]
    assert abs(g.width_mm - 6.0) < 0.005 and abs(g.depth_mm - 1.8) < 0.005
    assert abs(0.5 * (g.x_left_mm + g.x_right_mm) - np.cos(a) * 1.5) < 0.005
    xc, zc, R, rms = fit_circle(3 + 2 * np.cos(np.linspace(0, 2, 50)), 1 + 2 * np.sin(np.linspace(0, 2, 50)))
    assert np.allclose([xc, zc, R], [3, 1, 2], atol=1e-9) and rms < 1e-9


def _camera_json(path, cam: CameraModel):
    path.write_text(json.dumps({"schema_version": 1, "kind": "camera_intrinsics", **cam.to_dict()}))
    return path


def _plane_json(path, plane: LightPlane, cam: CameraModel):
    fit = PlaneFit(plane, 0.0, 0.0, 0.0, 0, 0, [], (0.0, 0.0), 0.0)
    return save_light_plane(path, light_plane_dict(fit, cam))


def test_profile_cli_csv_and_ply(concave, tmp_path, capsys):
    sc, frames = concave
    img = tmp_path / "f0.png"
    cv2.imwrite(str(img), frames[0].image)
    cam_json = _camera_json(tmp_path / "camera.json", sc.camera)
    plane_json = _plane_json(tmp_path / "plane.json", _true_plane(sc), sc.camera)
    out, ply = tmp_path / "points.csv", tmp_path / "cloud.ply"
    assert main(["profile", "--camera", str(cam_json), "--plane", str(plane_json), str(img), "--out", str(out),
                 "--sensor", "--ply", str(ply)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert rows and set(rows[0]) >= {"image", "u", "v", "x_mm", "y_mm", "z_mm"}
    pc = np.array([[float(r["x_mm"]), float(r["y_mm"]), float(r["z_mm"])] for r in rows])
    ps = apply_T(invert_T(sc.rig.T_cam_sensor), pc)
    T_ws = np.array(frames[0].meta["T_work_sensor"])
    pw = apply_T(T_ws, ps)
    assert np.sqrt(np.mean((pw[:, 2] - sc.work.height(pw[:, 0])) ** 2)) < 0.01
    from core.io.pointcloud import read_ply

    cloud = read_ply(ply)
    assert np.allclose(cloud["points"], pc, atol=1e-4)


def test_profile_cli_rejects_a_plane_of_another_camera(concave, tmp_path, capsys):
    sc, frames = concave
    img = tmp_path / "f0.png"
    cv2.imwrite(str(img), frames[0].image)
    cam_json = _camera_json(tmp_path / "camera.json", sc.camera)
    other = CameraModel(sc.camera.K, sc.camera.dist, sc.camera.size, "another-camera")
    plane_json = _plane_json(tmp_path / "plane.json", _true_plane(sc), other)
    out = tmp_path / "points.csv"
    out.write_text("keep me\n")
    assert main(["profile", "--camera", str(cam_json), "--plane", str(plane_json), str(img), "--out", str(out)]) == 2
    assert "another-camera" in capsys.readouterr().err
    assert out.read_text() == "keep me\n"
    # an image of another size than the calibration
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), frames[0].image[:512, :640])
    plane_ok = _plane_json(tmp_path / "plane_ok.json", _true_plane(sc), sc.camera)
    assert main(["profile", "--camera", str(cam_json), "--plane", str(plane_ok), str(small), "--out", str(out)]) == 2
    assert "640x512" in capsys.readouterr().err and out.read_text() == "keep me\n"


def test_profile_cli_reads_a_vertical_line_per_row(concave, tmp_path, capsys):
    """A line running down the image (the real photos' layout): the default (automatic
    orientation) gives one point per row on the line; forcing horizontal warns."""
    from core.sim.laser_scenes import synthetic_stripe

    sc, _frames = concave
    rng = np.random.default_rng(21)
    st = synthetic_stripe(width=1024, height=1280, rng=rng, sigma_px=2.0, read_noise_dn=2.0, speckle=0.05,
                          amplitude_dn=150.0, centre=lambda r: 600.0 + 0.05 * r)
    img = tmp_path / "vertical.png"
    cv2.imwrite(str(img), np.ascontiguousarray(st.image.T))  # 1280 x 1024, column u = 600 + 0.05 v
    cam_json = _camera_json(tmp_path / "camera.json", sc.camera)
    plane_json = _plane_json(tmp_path / "plane.json", _true_plane(sc), sc.camera)
    out = tmp_path / "points.csv"
    assert main(["profile", "--camera", str(cam_json), "--plane", str(plane_json), str(img), "--out", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    uv = np.array([[float(r["u"]), float(r["v"])] for r in rows])
    assert len(uv) > 0.98 * 1024 and np.allclose(uv[:, 1], np.rint(uv[:, 1]))  # one point per row
    err = uv[:, 0] - st.v_true[np.rint(uv[:, 1]).astype(int)]
    assert np.sqrt(np.mean(err**2)) < 0.05
    capsys.readouterr()
    assert main(["profile", "--camera", str(cam_json), "--plane", str(plane_json), str(img), "--out", str(out),
                 "--orientation", "horizontal"]) in (0, 2)
    assert "runs vertically" in capsys.readouterr().err
