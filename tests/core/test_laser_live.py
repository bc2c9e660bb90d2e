"""core.laser.live: the live profiler on simulated cell frames against the simulator's ground truth
(truth only as the independent reference), lost-column flags and intensities, robot-base placement,
resampling, and a whole scan assembled with the lost-data repair."""
from __future__ import annotations

import numpy as np
import pytest

from core.camera import invert_T, make_T, rot_x, rot_z
from core.laser.live import (FLAG_LOST, LASER_SCENES, NOMINAL_SOURCE, LaserCalibration, LiveProfiler, ProfileRow,
                             assemble_scan, nominal_calibration_for, resample_profile)
from core.laser.stripe import FLAG_DOUBLED, extract_stripe


@pytest.fixture(scope="module")
def cell():
    from core.sim.cell import make_cell

    sc = make_cell()
    return sc, [sc.render(i) for i in (0, 40, 80)]


@pytest.fixture(scope="module")
def profiler():
    return LiveProfiler(nominal_calibration_for("cell"))


def _truth_dz(points: np.ndarray, frame) -> np.ndarray:
    """Measured z minus the simulator's true profile (workpiece frame), at the truth's x."""
    tw = np.asarray(frame.meta["truth"]["profile_work_mm"], float)
    o = np.argsort(points[:, 0])
    zi = np.interp(tw[:, 0], points[o, 0], points[o, 2], left=np.nan, right=np.nan)
    return zi - tw[:, 2]


def _reflection(frame, cols: slice, gain: float = 0.6, shift_px: int = 200) -> np.ndarray:
    """The frame's image with a second, shifted copy of the line in ``cols`` (a reflection), kept
    away from the true line so that the true line's pixels are unchanged."""
    img = frame.image.astype(np.int32)
    v = np.asarray(frame.meta["truth"]["stripe_v_px"], float)
    rows = np.arange(img.shape[0])[:, None]
    far = np.abs(rows - v[None, :]) > 25
    add = np.where(far, gain * np.roll(img, shift_px, axis=0), 0)
    out = img.copy()
    out[:, cols] += add[:, cols].astype(np.int32)
    return np.clip(out, 0, 255).astype(np.uint8)


def test_nominal_calibration_is_the_rig_and_marked():
    from core.sim.profile_sensor import ProfileSensorRig

    rig = ProfileSensorRig()
    for name in ("cell", "sim:concave"):
        cal = nominal_calibration_for(name)
        assert cal is not None and cal.source == NOMINAL_SOURCE and cal.nominal
        assert "simulator nominal" in cal.describe()
        n, d = rig.light_plane_cam()
        np.testing.assert_allclose(cal.plane.normal, n, atol=1e-12)
        assert cal.plane.distance_mm == pytest.approx(d)
        assert cal.camera.size == rig.camera.size
    assert nominal_calibration_for("light-plane") is None and nominal_calibration_for("pool") is None
    assert set(LASER_SCENES) == {"cell", "concave"}


def test_measured_profile_agrees_with_truth(cell, profiler):
    sc, frames = cell
    for f in frames:
        lp = profiler.process(f.image, encoder_mm=f.meta["encoder_mm"], index=f.index)
        W = f.image.shape[1]
        assert lp.x_mm.shape == lp.z_mm.shape == lp.intensity.shape == lp.flags.shape == (W,)
        assert lp.scan_frame == "travel" and lp.n_points > 0.97 * W
        dz = _truth_dz(lp.points_scan, f)
        assert np.nanmedian(np.abs(dz)) < 0.05
        # independent second reference: the workpiece's true height under each measured point
        p = lp.points_scan
        assert np.median(np.abs(p[:, 2] - sc.work.height(p[:, 0], p[:, 1]))) < 0.02
        # per-column arrays: measured columns have x, z; the scan points are those columns, placed by the encoder
        m = lp.measured
        assert np.isfinite(lp.z_mm[m]).all() and np.isnan(lp.z_mm[~m]).all()
        np.testing.assert_allclose(np.sort(lp.points_scan[:, 0]), np.sort(lp.x_mm[m]), atol=1e-9)
        np.testing.assert_allclose(lp.points_scan[:, 1], f.meta["encoder_mm"], atol=1e-6)
        assert lp.lost_fraction < 0.02
        figs = lp.figures()
        assert figs["Profile points"] == lp.n_points and figs["Processing (ms)"] > 0


def test_lost_columns_are_flagged_with_x_and_intensity(cell, profiler):
    _, frames = cell
    f = frames[1]
    ref = profiler.process(f.image, encoder_mm=f.meta["encoder_mm"])
    # a reflection over columns 520..600: doubled -> lost, but the true line's intensity is measured
    img = _reflection(f, slice(520, 600))
    lp = profiler.process(img, encoder_mm=f.meta["encoder_mm"])
    lost = (lp.flags & FLAG_LOST) != 0
    band = np.zeros_like(lost)
    band[520:600] = True
    assert lost[band].mean() > 0.95 and lost[~band].mean() < 0.02
    assert ((lp.flags[band] & FLAG_DOUBLED) != 0).mean() > 0.95
    assert np.isnan(lp.z_mm[lost]).all()
    np.testing.assert_allclose(lp.x_mm[band], ref.x_mm[band], atol=0.01)      # x from the interpolated row
    np.testing.assert_allclose(lp.intensity[band], ref.intensity[band], rtol=0.25)
    # a blanked band (no line at all): lost, x still estimated, intensity sampled from the dark image
    img2 = f.image.copy()
    img2[:, 300:340] = np.median(f.image[:, 300:340])
    lp2 = profiler.process(img2, encoder_mm=f.meta["encoder_mm"])
    assert ((lp2.flags[300:340] & FLAG_LOST) != 0).all()
    np.testing.assert_allclose(lp2.x_mm[300:340], ref.x_mm[300:340], atol=0.01)
    assert np.all(lp2.intensity[300:340] < 0.5 * np.nanmedian(ref.intensity[300:340]))
    assert lp2.lost_fraction == pytest.approx(40 / 1280, abs=0.01)


def test_robot_pose_gives_base_frame_points(cell):
    """T_base_flange + hand-eye: points in the robot base agree with the truth in the workpiece
    frame when the base is chosen to be the workpiece frame."""
    sc, frames = cell
    f = frames[2]
    T_flange_cam = make_T(rot_z(0.3) @ rot_x(-0.2), [12.0, -30.0, 95.0])        # any hand-eye
    T_work_sensor = np.asarray(f.meta["T_work_sensor"], float)
    T_base_flange = T_work_sensor @ sc.rig.T_sensor_cam @ invert_T(T_flange_cam)  # base = workpiece
    nom = nominal_calibration_for(sc)
    cal = LaserCalibration(nom.camera, nom.plane, T_flange_cam, nom.source, nom.label)
    lp = LiveProfiler(cal).process(f.image, T_base_flange=T_base_flange)
    assert lp.scan_frame == "base"
    assert np.nanmedian(np.abs(_truth_dz(lp.points_scan, f))) < 0.05
    # without encoder and pose: the sensor frame (y = 0)
    lp0 = LiveProfiler(nom).process(f.image)
    assert lp0.scan_frame == "sensor" and np.abs(lp0.points_scan[:, 1]).max() < 1e-6


def test_wrong_image_size_is_refused(profiler):
    with pytest.raises(ValueError, match="640x480 px but the camera calibration is for 1280x1024"):
        profiler.process(np.zeros((480, 640), np.uint8))


def test_resample_profile_marks_lost_and_saturated():
    x = np.linspace(-5, 5, 301)
    z = np.sin(x)
    inten = 100 + 10 * np.cos(x)
    flags = np.zeros(301, np.int32)
    flags[100:130] |= FLAG_LOST
    flags[200:205] |= 1          # saturated
    z[100:130] = np.nan
    x[280:] = np.nan             # unknown x at the end
    g = np.arange(-4.9, 4.9, 0.05)
    zr, ir, usable, lost = resample_profile(x, z, inten, flags, g)
    xl0, xl1 = x[100], x[129]
    inband = (g >= xl0 + 0.02) & (g <= xl1 - 0.02)
    assert lost[inband].all() and np.isnan(zr[inband]).all()
    far = (g < xl0 - 0.05) | ((g > xl1 + 0.05) & (g < x[279]))
    np.testing.assert_allclose(zr[far], np.sin(g[far]), atol=2e-3)
    np.testing.assert_allclose(ir[g < x[279]], 100 + 10 * np.cos(g[g < x[279]]), atol=0.1)
    sat = (g > x[200] + 0.02) & (g < x[204] - 0.02)
    near_sat = (g > x[200] - 0.05) & (g < x[204] + 0.05)
    assert not usable[sat].any() and usable[far & ~near_sat].all()
    beyond = g > x[279] + 0.02
    assert np.isnan(zr[beyond]).all() and not lost[beyond].any()      # outside the known x: not "lost"


def test_assembled_scan_keeps_measured_and_flags_repaired(cell, profiler):
    """Lost columns (a reflection near the crown) in every cell profile: measured points are exactly
    the measured columns and agree with the true surface; whatever the repair fills in is flagged,
    never counted as measured, and only fills cells no measured point reaches."""
    from core.laser.live import repair_geometry_for
    from core.laser.scan import ScanAssembler

    sc, frames = cell
    rows = []
    n_measured = 0
    for f in frames:
        lp = profiler.process(_reflection(f, slice(600, 700)), encoder_mm=f.meta["encoder_mm"])
        rows.append(ProfileRow.from_live(lp, f.meta["encoder_mm"], None, f.t_s))
        n_measured += lp.n_points
    asm = ScanAssembler(profiler.T_cam_sensor, mode="encoder")
    geo = repair_geometry_for(profiler.calibration)
    assert geo.laser_z_mm == pytest.approx(sc.rig.laser_standoff_mm)
    assert geo.cam_z_mm == pytest.approx(sc.rig.camera_distance_mm * np.cos(np.deg2rad(sc.rig.triangulation_deg)))
    scan = assemble_scan(rows, asm, dx_mm=0.05, method="model", geometry=geo)
    assert int((~scan.repaired).sum()) == n_measured
    assert scan.n_lost >= 3 * 55 and scan.n_repaired <= scan.n_lost     # 100 columns = 3.1 mm = 62 grid points
    meas = scan.points[~scan.repaired]
    assert np.median(np.abs(meas[:, 2] - sc.work.height(meas[:, 0], meas[:, 1]))) < 0.02
    hm = scan.heightmap
    assert hm.dx_mm == 0.05 and hm.dy_mm == pytest.approx(40 * sc.speed_mm_s / sc.nominal_fps)
    assert hm.shape[0] == 3 and scan.repaired_mask.shape == hm.shape
    assert not (scan.repaired_mask & ~np.isfinite(hm.z_mm)).any()
    assert int(scan.repaired_mask.sum()) <= scan.n_repaired
    none = assemble_scan(rows, asm, method="none")
    assert none.n_repaired == 0 and not none.repaired.any() and len(none.points) == n_measured
    assert not none.repaired_mask.any()


def test_assembled_scan_repair_matches_paper_001_repair_on_a_lap_weld():
    """Profiles of the simulated lap weld (stripe loss, intensity kept) as live rows: the scan's
    repair gives what core.laser.repair.repair_scan gives on the same data, close to the truth."""
    import dataclasses

    from core.laser.repair import REPAIRED, RepairGeometry, repair_scan
    from core.laser.scan import ScanAssembler
    from core.sim.specimens import lap_weld_scan

    s = lap_weld_scan(n_profiles=30, seed=3)
    rows = []
    for i, y in enumerate(s.y_mm):
        fl = np.where(np.isnan(s.z_mm[i]), FLAG_LOST, 0) | np.where(s.saturated[i], 1, 0)
        rows.append(ProfileRow(s.x_mm.astype(np.float32), s.z_mm[i].astype(np.float32),
                               s.intensity[i].astype(np.float32), fl.astype(np.int16), float(y)))
    geo = RepairGeometry(**dataclasses.asdict(s.geometry))
    asm = ScanAssembler(np.eye(4), mode="encoder")
    ref = repair_scan(s.x_mm, s.z_mm, s.intensity, ~s.saturated, geometry=geo)
    # on the rows' own x grid the inputs are the same (up to float32): the same repair
    same = assemble_scan(rows, asm, dx_mm=0.05, geometry=geo, grid_x_mm=s.x_mm)
    assert same.n_lost == ref.n_lost
    assert same.n_repaired == pytest.approx(ref.n_repaired, rel=0.01)
    # on its default grid (0.5..99.5 % of x) the figures stay close
    scan = assemble_scan(rows, asm, dx_mm=0.05, geometry=geo)
    assert scan.n_lost == pytest.approx(ref.n_lost, rel=0.03)
    assert scan.n_repaired == pytest.approx(ref.n_repaired, rel=0.15)
    assert scan.n_repaired > 0.6 * scan.n_lost
    rep = scan.points[scan.repaired]
    i = np.rint((rep[:, 1] - s.y_mm[0]) / (s.y_mm[1] - s.y_mm[0])).astype(int)
    zt = np.array([np.interp(x, s.x_mm, s.truth.z_mm[k]) for x, k in zip(rep[:, 0], i)])
    d = ref.status == REPAIRED
    assert np.median(np.abs(rep[:, 2] - zt)) < 1.2 * np.median(np.abs(ref.z_mm[d] - s.truth.z_mm[d])) + 0.005
    assert np.median(np.abs(rep[:, 2] - zt)) < 0.08
    assert scan.repaired_mask.sum() > 0


def test_stripe_cost_dominates(cell, profiler):
    """The profiler adds little to the stripe detector (best of 3; machine may be loaded)."""
    import time

    f = cell[1][0]
    best_s = best_p = np.inf
    for _ in range(3):
        t = time.perf_counter()
        extract_stripe(f.image)
        best_s = min(best_s, time.perf_counter() - t)
        t = time.perf_counter()
        profiler.process(f.image, encoder_mm=0.0)
        best_p = min(best_p, time.perf_counter() - t)
    assert best_p < 2.5 * best_s + 0.01
