"""The "Stereo (dot matrix)" wizard page: capture from the simulated stage, flags, re-take, Solve in a
worker, the 3-D view, Save -> context; folder input with unequal counts; a screenshot."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from app.context import AppContext
from app.workers import live_tasks, stop_all_tasks
from PySide6.QtCore import Qt

from core.calib.preset_stereo import PresetStereoCalibration

pytestmark = pytest.mark.gl


@pytest.fixture
def ctx(tmp_path, monkeypatch):
    monkeypatch.setenv("WELDSCOPE_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.setenv("WELDSCOPE_DATA_DIR", str(tmp_path / "data"))
    return AppContext()


@pytest.fixture
def page(qtbot, show_page, ctx):
    from app.calibrate.steps.preset_stereo import STEP

    w = STEP.factory(ctx)
    show_page(w, (1500, 900))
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
    # one numbering: the stage line, the list and the messages all say "plane N of 6" (1-based)
    assert "plane 1 of 6" in page.stage_label.text() and "step 0" not in page.stage_label.text()
    assert page.plane_list.item(0).text().split()[0] == "\u25b61"
    assert not page.solve_btn.isEnabled()          # nothing captured: nothing to solve
    page.capture_current()                 # plane 1
    wait_idle(qtbot, page)
    assert page.plane_states()[0] == "ok" and page.current == 1
    assert "y = -6.00 mm: plane 2 of 6" in page.stage_label.text()
    assert page.plane_list.item(1).text().split()[:3] == ["\u25b62", "-6.00", "EMPTY"]
    assert not page.solve_btn.isEnabled()          # 1 usable plane: still not enough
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
    assert page.solve_btn.isEnabled()
    page.plane_list.setCurrentRow(2)
    assert "red origin" in page.plane_msg.text()
    assert page.plane_msg.text().startswith("Plane 3 of 6 (y = -2.00 mm): REFUSED")
    assert "plane 3 of 6" in page.plane_list.item(2).toolTip()
    # the list is never clipped: short reasons that fit its smallest width in the application's
    # style, no horizontal scrolling
    import resources
    page.setStyleSheet(resources.stylesheet())
    qtbot.wait(20)
    fm = page.plane_list.fontMetrics()
    width = page.plane_list.minimumWidth() - page.plane_list.verticalScrollBar().sizeHint().width() - 8
    for i in range(page.plane_list.count()):
        assert fm.horizontalAdvance(page.plane_list.item(i).text()) < width, page.plane_list.item(i).text()
    assert page.plane_list.item(2).text().split(None, 3)[1:] == ["-2.00", "REFUSED", "no red origin"]
    assert page.plane_list.horizontalScrollBarPolicy() == Qt.ScrollBarPolicy.ScrollBarAlwaysOff
    # a plane refused in one image but partial in the other never says its dots are used
    page._scene.origin_hidden_planes = ()
    dl, dr = page.slots[2]["det"]
    half = page.slots[3]["left"].copy()
    half[:, :250] = 60
    from core.calib.dots import detect_plane
    dp = detect_plane(half, page.target, what="plane 3 of 6 (y = -2.00 mm), left image")
    assert dp.status == "partial"
    page.slots[2]["det"] = (dp, dr)
    page._show_plane(2)
    assert "used where dots were found" not in page.plane_msg.text() and "not used" in page.plane_msg.text()
    page.slots[2]["det"] = (dl, dr)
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
    # 3-D: axes with mm labels, the plane-y scale bar and a legend naming the volume and the test points
    pl = page.scene3d.plotter
    axes = pl.renderer.cube_axes_actor
    assert axes is not None and axes.GetXTitle() == "x (mm)" and axes.GetZTitle() == "z (mm)"
    assert "plane y (mm)" in pl.scalar_bars.keys()
    legend = page.view3d_note.text()
    assert "calibrated volume (6 planes" in legend and f"test points ({sim['n_reconstructed']} reconstructed)" in legend
    assert "#e0e0e0" in legend and "#ff3030" in legend        # the swatches have the actors' colours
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
