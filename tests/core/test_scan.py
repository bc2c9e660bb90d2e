"""Scan assembly (encoder / speed / robot poses) into a point cloud and a height map; PLY files."""
from __future__ import annotations

import numpy as np
import pytest

from core.camera import apply_T, invert_T, make_T, rot_x, rot_z
from core.errors import InputError
from core.io.pointcloud import read_ply, write_ply
from core.laser.plane import LightPlane
from core.laser.profile import reconstruct_profile
from core.laser.scan import ScanAssembler, heightmap_from_points
from core.laser.stripe import extract_stripe
from core.sim.cell import make_cell


@pytest.fixture(scope="module")
def cell_frames():
    sc = make_cell(speed_mm_s=10.0, fps=25.0)
    frames = [sc.render(i) for i in range(0, 24, 8)]  # 3 frames, 3.2 mm apart
    return sc, frames


def _profiles(sc, frames):
    n, d = sc.rig.light_plane_cam()
    pl = LightPlane(n, d)
    return [reconstruct_profile(sc.camera, pl, extract_stripe(f.image)) for f in frames]


def test_encoder_scan_matches_the_workpiece(cell_frames):
    sc, frames = cell_frames
    profs = _profiles(sc, frames)
    scan = ScanAssembler(sc.rig.T_cam_sensor, mode="encoder")
    for p, f in zip(profs, frames):
        scan.add(p, f.meta)
    cloud = scan.cloud()
    assert scan.n_profiles == 3 and len(cloud) > 3 * 1000
    # scan frame = sensor frame at encoder 0 = workpiece frame (the cell moves along +y only)
    dz = cloud[:, 2] - sc.work.height(cloud[:, 0], cloud[:, 1])
    assert np.median(np.abs(dz)) < 0.01 and np.sqrt(np.mean(dz**2)) < 0.03
    hm = scan.heightmap(0.2, 3.2)
    assert hm.shape[0] == 3
    ok = np.isfinite(hm.z_mm)
    xx, yy = np.meshgrid(hm.x_mm, hm.y_mm)
    assert np.nanmedian(np.abs(hm.z_mm[ok] - sc.work.height(xx[ok], yy[ok]))) < 0.02


def test_speed_and_robot_modes_agree_with_encoder(cell_frames):
    sc, frames = cell_frames
    profs = _profiles(sc, frames)
    enc = ScanAssembler(sc.rig.T_cam_sensor, mode="encoder")
    spd = ScanAssembler(sc.rig.T_cam_sensor, mode="speed", speed_mm_s=sc.speed_mm_s)
    T_flange_cam = make_T(rot_z(0.3) @ rot_x(0.2), [12.0, -40.0, 85.0])
    T_base_work = make_T(rot_z(1.1), [800.0, 150.0, 20.0])
    rob = ScanAssembler(sc.rig.T_cam_sensor, mode="robot", T_flange_cam=T_flange_cam)
    for p, f in zip(profs, frames):
        enc.add(p, f.meta)
        spd.add(p, {}, t_s=f.t_s)
        T_base_cam = T_base_work @ np.array(f.meta["T_work_sensor"]) @ sc.rig.T_sensor_cam
        rob.add(p, {"T_base_flange": (T_base_cam @ invert_T(T_flange_cam)).tolist()})
    assert np.allclose(enc.cloud(), spd.cloud(), atol=1e-9)
    assert np.allclose(apply_T(T_base_work, enc.cloud()), rob.cloud(), atol=1e-6)
    with pytest.raises(InputError, match="hand-eye"):
        ScanAssembler(sc.rig.T_cam_sensor, mode="robot")
    with pytest.raises(InputError, match="encoder"):
        enc.add(profs[0], {})


def test_heightmap_binning_is_exact_on_a_plane():
    rng = np.random.default_rng(0)
    p = np.column_stack([rng.uniform(0, 10, 20000), rng.uniform(0, 5, 20000), np.zeros(20000)])
    p[:, 2] = 0.5 * p[:, 0] - 0.2 * p[:, 1] + 1.0
    hm = heightmap_from_points(p, 1.0, 0.5, x_range=(0.0, 10.0), y_range=(0.0, 5.0))
    assert hm.shape == (11, 11)
    xx, yy = np.meshgrid(hm.x_mm, hm.y_mm)
    inner = np.s_[1:-1, 1:-1]  # border cells are half cells: their mean is off-centre
    assert np.allclose(hm.z_mm[inner], (0.5 * xx - 0.2 * yy + 1.0)[inner], atol=0.06)  # ~165 random points per cell


def test_ply_roundtrip_and_open3d(tmp_path):
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(500, 3)) * 10
    inten = rng.uniform(0, 255, 500)
    path = write_ply(tmp_path / "c.ply", pts, inten, comment="test cloud")
    d = read_ply(path)
    assert np.allclose(d["points"], pts) and np.allclose(d["intensity"], inten, atol=1e-3)
    import open3d as o3d

    pc = o3d.io.read_point_cloud(str(path))
    assert np.allclose(np.asarray(pc.points), pts)
