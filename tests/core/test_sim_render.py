"""The renderer's ground truth agrees with OpenCV's projection (independent code path)."""
from __future__ import annotations

import cv2
import numpy as np

from core.camera import CameraModel, T_from_rvec_tvec, apply_T, rvec_tvec_from_T
from core.sim.render import intersect_heightfield, intersect_plane, render_plane
from core.sim.workpiece import HeightGrid


def _cam():
    return CameraModel.from_sensor(8.0, 5.2, (320, 256), dist=np.array([-0.12, 0.05, 0.001, -0.0008, 0.0]))


def test_plane_hits_project_back_to_their_pixels():
    cam = _cam()
    T = T_from_rvec_tvec([0.3, -0.2, 0.1], [5, -3, 120])
    x, y, valid = intersect_plane(cam, T, supersample=1)
    assert valid.all()
    pts = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    rvec, tvec = rvec_tvec_from_T(T)
    uv, _ = cv2.projectPoints(pts, rvec, tvec, cam.K, cam.dist)
    vv, uu = np.mgrid[0:256, 0:320]
    err = np.hypot(uv[:, 0, 0] - uu.ravel(), uv[:, 0, 1] - vv.ravel())
    assert err.max() < 0.01


def test_rendered_dot_centroid_matches_projection():
    cam = _cam()
    T = T_from_rvec_tvec([0.2, 0.25, 0.0], [0, 0, 100])
    centre = np.array([4.0, -3.0, 0.0])

    def albedo(x, y):
        return np.where((x - centre[0]) ** 2 + (y - centre[1]) ** 2 < 1.0**2, 1.0, 0.0)

    img = render_plane(cam, T, albedo, supersample=4, background=0.0)
    w = img / img.sum()
    vv, uu = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    c = np.array([(w * uu).sum(), (w * vv).sum()])
    rvec, tvec = rvec_tvec_from_T(T)
    uv, _ = cv2.projectPoints(centre[None], rvec, tvec, cam.K, cam.dist)
    # a projected disc's centroid is within a small perspective bias of the projected centre
    assert np.hypot(*(c - uv.ravel())) < 0.15


def test_heightfield_hits_lie_on_surface_and_project_back():
    cam = _cam()
    xs = np.arange(-40, 40.01, 0.1)
    xx, yy = np.meshgrid(xs, xs)
    z = 2.0 * np.exp(-(xx**2 + yy**2) / 50.0)
    grid = HeightGrid(z, -40.0, -40.0, 0.1)
    T_cam_world = T_from_rvec_tvec([np.pi - 0.3, 0.0, 0.0], [0, 0, 110])
    p, valid = intersect_heightfield(cam, T_cam_world, grid.height, 1, z_guess=2.5)
    assert valid.mean() > 0.99
    pv = p[valid]
    assert np.abs(pv[:, 2] - grid.height(pv[:, 0], pv[:, 1])).max() < 1e-3
    uv = cam.project(apply_T(T_cam_world, pv))
    vv, uu = np.mgrid[0:256, 0:320]
    err = np.hypot(uv[:, 0] - uu[valid], uv[:, 1] - vv[valid])
    assert err.max() < 0.01


def test_cell_scene_truth_stripe_projects_from_truth_points():
    from core.sim.scenes import make_scene

    s = make_scene("cell")
    f = s.render(5)
    v = np.array(f.meta["truth"]["stripe_v_px"])
    assert np.isfinite(v).mean() > 0.95
    # the true 3-D stripe points project onto the true stripe rows (every 8th column)
    T_ws = np.array(f.meta["T_work_sensor"])
    T_cam_work = s.rig.T_cam_sensor @ np.linalg.inv(T_ws)
    P = np.array(f.meta["truth"]["profile_work_mm"])
    ok = np.isfinite(P).all(axis=1)
    uv = s.camera.project(apply_T(T_cam_work, P[ok]))
    cols = np.arange(0, s.camera.width, 8)[ok]
    assert np.abs(uv[:, 0] - cols).max() < 0.6
    assert np.abs(uv[:, 1] - v[cols]).max() < 0.05
    # the stripe is visible in the image where the truth says
    img = f.image.astype(float)
    rows = np.argmax(img, axis=0)
    good = np.isfinite(v)
    assert np.median(np.abs(rows[good] - v[good])) < 1.5
