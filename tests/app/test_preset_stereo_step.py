"""The "Stereo (dot matrix)" wizard page: capture from the simulated stage, flags, re-take, Solve in a
worker, the 3-D view, Save -> context; folder input with unequal counts; a screenshot."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from app.context import AppContext
from app.workers import live_tasks, stop_all_tasks
from core.calib.preset_stereo import PresetStereoCalibration

pytestmark = pytest.mark.gl


@pytest.fixture
def ctx(tmp_path, monkeypatch):
    monkeypatch.setenv("WELDSCOPE_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.setenv("WELDSCOPE_DATA_DIR", str(tmp_path / "data"))
    return AppContext()


@pytest.fixture
def page(qtbot, ctx):
    from app.calibrate.steps.preset_stereo import STEP

    w = STEP.factory(ctx)
    qtbot.addWidget(w)
    w.resize(1500, 900)
    w.show()
    qtbot.waitExposed(w)
    yield w
    stop_all_tasks()
    assert live_tasks() == 0
    w.close()


def wait_idle(qtbot, page, timeout=60000):
    qtbot.waitUntil(lambda: page._task is not None and not page._task.running and live_tasks() == 0, timeout=timeout)


def test_step_registered():
    from app.registry import calibration_steps

    steps = {s.key: s for s in calibration_steps()}
    assert steps["preset_stereo"].order == 40
    assert steps["preset_stereo"].title == "Stereo (dot matrix)"


def test_capture_flag_retake_solve_save(qtbot, page, ctx):
    page.first_spin.setValue(-10.0)
    page.step_spin.setValue(4.0)
    page.count_spin.setValue(6)            # y = -10, -6, ..., +10
    assert page.planes_y == [-10.0, -6.0, -2.0, 2.0, 6.0, 10.0]
    assert "step 0 of 5" in page.stage_label.text()
    page.capture_current()                 # plane 1
    wait_idle(qtbot, page)
    assert page.plane_states()[0] == "ok" and page.current == 1
    assert "step 1 of 5" in page.stage_label.text()
    # the detected dots and their indices are drawn over both images
    ov = page.left_view.overlays()
    kinds = {type(o).__name__ for o in ov}
    assert {"Points", "Text"} <= kinds
    labels = [o.text for o in ov if type(o).__name__ == "Text"]
    assert "origin (0,0)" in labels and "5,-5" in labels and "0,-10" in labels, labels
    # the stage hides the red dot at plane 3: the page flags it, then the technician re-takes it
    page.sim_scene().origin_hidden_planes = (2,)
    page.capture_all()
    wait_idle(qtbot, page)
    states = page.plane_states()
    assert states[2] == "refused" and states.count("ok") == 5
    assert page.plane_list.item(2).data(0x0100) == "refused"
    page.plane_list.setCurrentRow(2)
    assert "red origin" in page.plane_msg.text()
    page.sim_scene().origin_hidden_planes = ()
    page.retake_selected()
    wait_idle(qtbot, page)
    assert page.plane_states() == ["ok"] * 6
    page.solve()
    wait_idle(qtbot, page)
    assert page.solution is not None
    sim = page.solution["sim"]
    assert sim["mean_abs_error_mm"] <= 0.02 and sim["max_relative_error_pct"] < 0.6
    assert "leave-one-plane-out" in page.result_label.text() and "Simulated test points" in page.result_label.text()
    assert {"calibrated dots", "test points"} <= set(page.scene3d.names())
    page.scene3d.render_now()
    qtbot.wait(100)
    page.grab().save("/tmp/preset_stereo_page.png")
    path = page.save()
    assert ctx.calibration_path("preset_stereo") == path.resolve()
    cal = PresetStereoCalibration.load(path)
    assert cal.n_planes == 6


def test_folders_with_unequal_counts(qtbot, page, tmp_path):
    from app.calibrate.steps.preset_stereo import SRC_FOLDERS

    page.source_box.setCurrentText(SRC_FOLDERS)
    dl, dr = tmp_path / "L", tmp_path / "R"
    dl.mkdir()
    dr.mkdir()
    img = np.full((500, 600, 3), 200, np.uint8)
    for i in range(3):
        cv2.imwrite(str(dl / f"{i}.png"), img)
    for i in range(2):
        cv2.imwrite(str(dr / f"{i}.png"), img)
    assert not page.load_folders(dl, dr)
    assert "3 images in" in page.status.text() and "2 in" in page.status.text()
    cv2.imwrite(str(dr / "2.png"), img)
    assert page.load_folders(dl, dr)
    wait_idle(qtbot, page)
    assert page.count_spin.value() == 3
    assert page.plane_states() == ["refused"] * 3   # blank images: no dots, clearly flagged
    page.plane_list.setCurrentRow(0)
    assert "dots found" in page.plane_msg.text()


def test_live_frames_use_the_reported_stage_position(qtbot, page, ctx):
    from app.calibrate.steps.preset_stereo import SRC_LIVE
    from core.sim.dot_planes import DotPlanesScene

    page.step_spin.setValue(5.0)
    page.count_spin.setValue(5)            # y = -10, -5, 0, 5, 10
    page.source_box.setCurrentText(SRC_LIVE)
    page.capture_current()
    assert "No stereo frame" in page.status.text()
    frame = DotPlanesScene(first_mm=-10, step_mm=5.0, n_planes=5).render_plane(3)   # stage at y = +5
    ctx.frame_arrived.emit(frame)
    assert "reported by the controller" in page.stage_label.text()
    page.capture_current()
    wait_idle(qtbot, page)
    assert page.plane_states() == ["empty", "empty", "empty", "ok", "empty"]
    assert "controller" in page.plane_msg.text()
