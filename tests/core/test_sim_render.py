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


# --- the fast simulator paths (band-limited laser render, in-place sensor model) ---------------


def test_expose_noise_variance_matches_shot_plus_read_formula():
    """Flat field: per-pixel variance = signal_dn * max_dn / full_well + read^2 (+ 1/12 DN^2 rounding)."""
    from core.sim.sensor import expose

    flat = np.full((512, 512), 0.3, np.float32)
    for bit_depth, read, shot in ((12, 2.0, True), (8, 2.0, True), (8, 3.0, False)):
        max_dn = 2.0**bit_depth - 1
        img = expose(flat, np.random.default_rng(11), full_well_e=10000.0, read_noise_dn=read, black_level_dn=2.0,
                     bit_depth=bit_depth, shot_noise=shot).astype(float)
        signal_dn = 0.3 * max_dn
        var = (signal_dn * max_dn / 10000.0 if shot else 0.0) + read**2 + 1.0 / 12.0
        assert abs(img.var() / var - 1) < 0.03, (bit_depth, shot, img.var(), var)
        assert abs(img.mean() - (signal_dn + 2.0)) < 0.05


def test_expose_is_the_reference_sensor_model_value_for_value():
    from core.sim.sensor import _expose_reference, draw_normals, expose, expose_with_normals

    rad = np.random.default_rng(2).random((96, 128)).astype(np.float32) * 1.3  # includes saturation
    rad[5, 5] = -0.2
    cases = (dict(read_noise_dn=2.0, blur_sigma_px=0.6), dict(), dict(gain=1.7, bit_depth=12),
             dict(gain=0.8, blur_sigma_px=1.0, shot_noise=False), dict(full_well_e=0.0))
    for kw in cases:
        assert np.array_equal(expose(rad, None, **kw), _expose_reference(rad, None, **kw)), kw
        a = expose(rad, np.random.default_rng(4), **kw)
        b = _expose_reference(rad, np.random.default_rng(4), **kw)
        c = expose_with_normals(rad, draw_normals(np.random.default_rng(4), rad.shape), **kw)
        assert a.dtype == b.dtype and np.array_equal(a, b) and np.array_equal(c, b), kw
    colour = np.random.default_rng(5).random((40, 50, 3)) * 1.1  # float64, 3 channels
    assert np.array_equal(expose(colour, np.random.default_rng(6), blur_sigma_px=0.5),
                          _expose_reference(colour, np.random.default_rng(6), blur_sigma_px=0.5))


def test_secant_heightfield_equals_reference_iteration():
    """Dense steps (most rays active) and the refine_where path give the reference's values."""
    from core.sim.render import _secant_heightfield_reference, secant_heightfield, world_ray_components
    from core.sim.workpiece import bead_on_plate

    cam = _cam()
    work = bead_on_plate(width_mm=40.0, length_mm=40.0, seed=1)
    T_cam_world = T_from_rvec_tvec([np.pi - 0.6, 0.0, 0.0], [0, 5, 110])
    o, dx, dy, dz, inv_dz = world_ray_components(cam, T_cam_world, 1)
    for kw in (dict(iterations=8, tol_mm=1e-3), dict(iterations=12, tol_mm=1e-4),
               dict(iterations=8, tol_mm=1e-4, coarse_tol_mm=1e-2,
                    refine_where=lambda x, y, z: np.abs(y - 2.0) < 1.0)):
        a = secant_heightfield(o, dx, dy, dz, inv_dz, work.height, 2.7, **kw)
        b = _secant_heightfield_reference(o, dx, dy, dz, inv_dz, work.height, 2.7, **kw)
        for x, y in zip(a, b):
            assert np.array_equal(x, y)


def test_heightgrid_lookup_equals_chunked_remap():
    """The block lookup gives the same bilinear values as one-row remap chunks (the old layout)."""
    from core.sim.workpiece import bead_on_plate

    work = bead_on_plate(width_mm=30.0, length_mm=30.0, seed=2)
    rng = np.random.default_rng(3)
    x = rng.uniform(-16, 16, 70001).astype(np.float32)
    y = rng.uniform(-32, 32, 70001).astype(np.float32)
    mx = ((x - np.float32(work.x0)) / np.float32(work.dx)).reshape(1, -1)
    my = ((y - np.float32(work.y0)) / np.float32(work.dx)).reshape(1, -1)
    ref = np.concatenate([cv2.remap(work.z, mx[:, c:c + 32000], my[:, c:c + 32000], cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_REPLICATE) for c in range(0, mx.shape[1], 32000)], axis=1)
    assert np.array_equal(work.height(x, y), ref.ravel())
    assert np.array_equal(work.height(x[:70000].reshape(7, -1), y[:70000].reshape(7, -1)), ref[0, :70000].reshape(7, -1))
    assert work.z_max() == float(np.nanmax(work.z))
    gx, gy = work.gradient(x, y)
    n_ref = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
    n_ref = n_ref / np.linalg.norm(n_ref, axis=-1, keepdims=True)
    assert np.array_equal(work.normals(x, y), n_ref)


def test_laser_render_equals_reference_render_and_truth():
    """Band-limited render = the straightforward render, radiance and stripe truth value for value."""
    from core.sim.laser import _render_laser_view_reference, render_laser_view
    from core.sim.scenes import make_scene

    s = make_scene("cell")
    for index, kw in ((3, {}), (400, dict(glare=(600.0, 500.0, 80.0, 0.5))), (9, dict(coarse_step=3)),
                      (11, dict(coarse_step=4, ambient=0.0, speckle_contrast=0.0))):
        T_ws = s.T_work_sensor(index)
        T_cam_work = s.rig.T_cam_sensor @ np.linalg.inv(T_ws)
        laser = s.rig.laser_in(T_ws)
        a = render_laser_view(s.camera, T_cam_work, s.work, laser, seed=0, **kw)
        b = _render_laser_view_reference(s.camera, T_cam_work, s.work, laser, seed=0, **kw)
        assert np.isfinite(a.stripe_v_px).mean() > 0.9
        assert np.array_equal(a.radiance, b.radiance), (index, kw)
        assert np.array_equal(a.laser_radiance, b.laser_radiance)
        assert np.array_equal(a.stripe_v_px, b.stripe_v_px, equal_nan=True)
        assert np.array_equal(a.stripe_points_mm, b.stripe_points_mm, equal_nan=True)
    off_a = render_laser_view(s.camera, T_cam_work, s.work, None)
    off_b = _render_laser_view_reference(s.camera, T_cam_work, s.work, None)
    assert np.array_equal(off_a.radiance, off_b.radiance) and np.isnan(off_a.stripe_v_px).all()


def test_cell_frames_are_deterministic_and_equal_the_reference_pipeline():
    """Frame i depends on (seed, i) only, and equals reference render + reference sensor model."""
    from core.sim.laser import _render_laser_view_reference
    from core.sim.scenes import make_scene
    from core.sim.sensor import _expose_reference

    s = make_scene("cell")
    f5, f2, f5b = s.render(5), s.render(2), s.render(5)
    assert np.array_equal(f5.image, f5b.image) and not np.array_equal(f5.image, f2.image)
    T_ws = s.T_work_sensor(5)
    out = _render_laser_view_reference(s.camera, s.rig.T_cam_sensor @ np.linalg.inv(T_ws), s.work,
                                       s.rig.laser_in(T_ws), seed=s.seed)
    ref = _expose_reference(out.radiance, np.random.default_rng((s.seed, 5)), read_noise_dn=s.read_noise_dn,
                            gain=s.gain, blur_sigma_px=0.6)
    assert np.array_equal(f5.image, ref)
    assert np.array_equal(np.array(f5.meta["truth"]["stripe_v_px"]), out.stripe_v_px, equal_nan=True)


def test_cell_frame_rendered_on_the_helper_thread_does_not_wait_for_itself():
    from core.sim.laser import worker_pool
    from core.sim.scenes import make_scene

    s = make_scene("cell")
    f = worker_pool().submit(s.render, 4).result(timeout=60)
    assert np.array_equal(f.image, s.render(4).image)
