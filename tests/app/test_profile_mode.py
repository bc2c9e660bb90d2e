"""Inspect > Profile on the simulated cell: live stripe overlay, 3-D profile, growing scan and
height map; with saved calibrations, and a plane from another camera refused."""
from __future__ import annotations

import json

import numpy as np
import pytest

import app.workers as workers
from app.context import AppContext

pytestmark = pytest.mark.gl


@pytest.fixture(scope="module")
def cell_frames():
    from core.sim.cell import make_cell

    sc = make_cell(speed_mm_s=10.0, fps=25.0)
    return sc, [sc.render(i) for i in range(0, 16, 4)]


@pytest.fixture
def mode(qtbot, show_page, env):
    from app.inspect.modes.profile import ProfileModePage

    ctx = AppContext()
    m = ProfileModePage(ctx)
    show_page(m, (1300, 700))
    yield m
    workers.stop_all_tasks()
    m.close()


def test_mode_is_registered():
    from app.registry import inspect_modes

    m = next(x for x in inspect_modes() if x.key == "profile")
    assert m.order == 10


def test_live_scan_on_the_simulated_cell(qtbot, mode, cell_frames):
    sc, frames = cell_frames
    for fr in frames:
        mode.context.frame_arrived.emit(fr)
        qtbot.wait(20)
    r = mode.proc.latest()
    assert r["n"] > 1200 and r["mode"] == "encoder"
    # the stripe overlay is the detector's output
    pts = mode.image_view.overlays()[0].xy
    vt = np.array(frames[-1].meta["truth"]["stripe_v_px"])
    col = np.rint(pts[:, 0]).astype(int)
    assert np.nanmedian(np.abs(pts[:, 1] - vt[col])) < 0.2
    # the scan has grown by four profiles and lies on the workpiece (scan frame = workpiece frame)
    assert mode.proc.scan_info() == ("encoder", 4)
    cloud = mode.proc.cloud()
    dz = cloud[:, 2] - sc.work.height(cloud[:, 0], cloud[:, 1])
    assert np.median(np.abs(dz)) < 0.02
    assert "simulator's exact" in mode.proc.label
    mode.update_views()
    qtbot.wait(300)
    assert {"cloud", "profile"} <= set(mode.scene3d.names())
    mode.scene3d.render_now()
    mode.grab().save("/tmp/profile_mode.png")
    mode.heightmap_box.setChecked(True)
    mode._hm_time = 0.0
    mode.update_views()
    qtbot.wait(300)
    assert "heightmap" in mode.scene3d.names() and mode.heightmap.shape[0] == 4
    mode.scene3d.render_now()
    mode.grab().save("/tmp/profile_mode_heightmap.png")
    # an encoder running backwards restarts the pass
    mode.context.frame_arrived.emit(frames[0])
    assert mode.proc.scan_info() == ("encoder", 1)
    mode.clear_scan()
    assert mode.proc.scan_info() == ("", 0)


def test_saved_calibrations_are_used_and_checked(qtbot, mode, cell_frames, env):
    from core.laser.plane import LightPlane, PlaneFit
    from core.laser.plane_file import light_plane_dict, save_light_plane
    from core.camera import CameraModel

    sc, frames = cell_frames
    cam = sc.camera
    cj = env / "camera.json"
    cj.write_text(json.dumps({"schema_version": 1, "kind": "camera_intrinsics", **cam.to_dict()}))
    n, d = sc.rig.light_plane_cam()
    fit = PlaneFit(LightPlane(n, d), 0.004, 0.01, 0.004, 100, 100, [], (10.0, 5.0), 40.0)
    other = CameraModel(cam.K, cam.dist, cam.size, "another-camera")
    bad = save_light_plane(env / "bad_plane.json", light_plane_dict(fit, other))
    mode.context.set_calibration("camera", cj)
    mode.context.set_calibration("light_plane", bad)
    assert "another-camera" in mode.calibration_note and mode.proc.plane is None
    good = save_light_plane(env / "plane.json", light_plane_dict(fit, cam))
    mode.context.set_calibration("light_plane", good)
    assert mode.proc.plane is not None and "plane.json" in mode.proc.label
    mode.context.frame_arrived.emit(frames[1])
    assert mode.proc.latest()["profile_sensor"] is not None and mode.proc.scan_info()[1] == 1
