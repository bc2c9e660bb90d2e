"""Calibrate > Light plane on simulated poses: capture in a worker, overlay, fit, 3-D view, alike-pose
warning, save; and the image-folder path."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

import app.workers as workers
from app.context import AppContext

pytestmark = pytest.mark.gl


@pytest.fixture
def page(qtbot, show_page, env):
    from app.calibrate.steps.light_plane import LightPlanePage

    ctx = AppContext()
    p = LightPlanePage(ctx, sim_poses=4)
    show_page(p, (1400, 850))
    yield p
    workers.stop_all_tasks()
    p.close()
    assert workers.live_tasks() == 0


def _capture(qtbot, page, n):
    for _ in range(n):
        before = len(page.observations)
        page.capture()
        qtbot.waitUntil(lambda: not page._busy() and len(page.observations) == before + 1, timeout=30000)


def test_step_is_registered():
    from app.registry import calibration_steps

    step = next(s for s in calibration_steps() if s.key == "light_plane")
    assert step.order == 20 and step.depends_on == ("camera",)


def test_simulated_session_fit_view_save(qtbot, page, env):
    from core.laser.plane_file import load_light_plane

    assert page.is_sim and "simulator's exact camera" in page.status_label.text()
    assert not page.save_button.isEnabled()
    _capture(qtbot, page, 1)
    assert page.fit is None and "at least two poses" in page.result_label.text()
    # the overlay shows the board outline and the stripe points used
    kinds = [type(o).__name__ for o in page.image_view.overlays()]
    assert kinds.count("Points") == 2 and "Polyline" in kinds
    _capture(qtbot, page, 2)
    qtbot.waitUntil(lambda: page.fit is not None and not page._busy(), timeout=20000)
    fit = page.fit
    assert fit.rms_mm <= 0.02 and len(fit.per_pose) == 3
    assert "RMS" in page.result_label.text() and page.pose_table.rowCount() == 3
    assert page.pose_table.item(0, 3).text() != "–"
    n_true, d_true = page.scene.light_plane
    assert np.degrees(np.arccos(abs(fit.plane.normal @ n_true))) < 0.05
    qtbot.waitUntil(lambda: page._scene3d is not None, timeout=5000)
    assert {"pose 0", "pose 1", "pose 2", "plane"} <= set(page._scene3d.names())
    qtbot.wait(300)
    page._scene3d.render_now()
    shot = page._scene3d.screenshot()
    cv2.imwrite("/tmp/light_plane_3d.png", shot[..., ::-1])
    colourful = (shot.max(axis=2).astype(int) - shot.min(axis=2)) > 90
    assert colourful.sum() > 300
    page.grab().save("/tmp/light_plane_page.png")

    path = page.save()
    assert path is not None and path.exists()
    assert page.context.calibration_path("light_plane") == path.resolve()
    lp = load_light_plane(path, camera=page.camera)
    assert lp.rms_mm == pytest.approx(fit.rms_mm) and json.loads(path.read_text())["schema_version"] == 1


def test_alike_poses_are_refused_with_a_message(qtbot, page):
    _capture(qtbot, page, 1)
    # the same pose twice: the lines coincide
    page.observations.append(page.observations[0])
    page.images.append(page.images[0])
    page._after_change()
    qtbot.waitUntil(lambda: not page._busy() and page.warning_label.text() != "", timeout=20000)
    assert page.fit is None and "too alike" in page.warning_label.text()
    assert not page.save_button.isEnabled()


def test_image_folder(qtbot, page, env):
    from core.sim.laser_scenes import LightPlaneScene

    sc = LightPlaneScene(n_poses=2, seed=5)
    folder = env / "imgs"
    folder.mkdir()
    for k in range(2):
        off, on, _t = sc.render_pair(k)
        cv2.imwrite(str(folder / f"p{k}_board.png"), off)
        cv2.imwrite(str(folder / f"p{k}_laser.png"), on)
    cv2.imwrite(str(folder / "stray_board.png"), off)  # no partner: reported, not used
    page.source_combo.setCurrentText("Image folder")
    assert page.camera is None and "Calibrate the camera first" in page.status_label.text()
    assert not page.folder_button.isEnabled()
    cam = env / "camera.json"
    cam.write_text(json.dumps({"schema_version": 1, "kind": "camera_intrinsics", **sc.camera.to_dict()}))
    page.context.set_calibration("camera", cam)
    assert page.camera is not None and page.folder_button.isEnabled()
    page.target_combo.setCurrentIndex(0)
    page.load_folder(folder)
    qtbot.waitUntil(lambda: page.fit is not None and not page._busy(), timeout=30000)
    assert len(page.observations) == 2 and page.fit.rms_mm <= 0.02
    assert "stray_board.png" in page.status_label.text()


def _mean_bgr(widget):
    img = widget.grab().toImage()
    w, h = img.width(), img.height()
    px = [img.pixelColor(x, y) for x in range(4, w - 4, 3) for y in range(4, h - 4, 3)]
    return np.mean([[c.blue(), c.green(), c.red()] for c in px], axis=0)


def test_preview_before_the_first_capture_and_disabled_save_look(qtbot, page):
    """Before any capture the image shows the next pose with the board outline, the line used and
    a message (it was an empty placeholder); the disabled Save button is not drawn as primary."""
    import resources
    from PySide6.QtWidgets import QApplication

    assert not page.observations
    qtbot.waitUntil(lambda: page._preview_result is not None and not page._preview_running(), timeout=30000)
    kinds = [type(o).__name__ for o in page.image_view.overlays()]
    assert "Polyline" in kinds and kinds.count("Points") == 2
    text = [o.text for o in page.image_view.overlays() if type(o).__name__ == "Text"]
    assert text and "ready to capture" in text[0]
    assert page.image_view.image_size() == page.camera.size
    # the overlay's line points lie on the simulator's exact light plane
    obs = page._preview_result["result"][0]
    n_true, d_true = page.scene.light_plane
    assert np.abs(obs.points_cam @ n_true - d_true).max() < 0.05
    app = QApplication.instance()
    old = app.styleSheet()
    try:
        app.setStyleSheet(resources.stylesheet())
        qtbot.wait(50)
        assert not page.save_button.isEnabled()
        b, g, r = _mean_bgr(page.save_button)
        assert b - r < 25, (b, g, r)  # grey, not the primary blue (#1f6fb0: b - r = 145)
        page.grab().save("/tmp/light_plane_preview.png")
    finally:
        app.setStyleSheet(old)
    # capturing takes the previewed pose (no second computation)
    _capture(qtbot, page, 1)
    assert page.observations[0].n_points == obs.n_points


def test_live_source_preview(qtbot, page, env):
    """Live source: every frame is shown at once, with the overlay of the latest processed frame
    (board outline, line points) and a message; a laser-off frame says there is no line."""
    sc = page._ensure_scene()  # the simulated poses as a live source (its render cache is warm)
    cam = env / "camera.json"
    cam.write_text(json.dumps({"schema_version": 1, "kind": "camera_intrinsics", **sc.camera.to_dict()}))
    page.context.set_calibration("camera", cam)
    page.source_combo.setCurrentText("Live source")
    page.target_combo.setCurrentIndex(0)
    assert page.camera is not None and not page.is_sim
    laser_on = sc.render(1)
    page._on_frame(laser_on)
    assert page.image_view.image_size() == sc.camera.size  # the live frame is shown at once
    qtbot.waitUntil(lambda: page._preview_key == ("live", 1) and not page._preview_running(), timeout=30000)
    page._on_frame(laser_on)
    text = [o.text for o in page.image_view.overlays() if type(o).__name__ == "Text"]
    assert text and text[0].startswith("Live:") and "ready to capture" in text[0]
    assert "Polyline" in [type(o).__name__ for o in page.image_view.overlays()]
    page.grab().save("/tmp/light_plane_live.png")
    # a laser-off frame: the preview says there is no line
    page._last_preview_t = 0.0
    page._on_frame(sc.render(0))
    qtbot.waitUntil(lambda: page._preview_key == ("live", 0) and not page._preview_running(), timeout=30000)
    text = [o.text for o in page.image_view.overlays() if type(o).__name__ == "Text"]
    assert "no laser line" in text[0]


def test_failed_task_frees_the_page_and_says_why(qtbot, page, env):
    """A folder that does not exist: the worker's error reaches the status line in technician words,
    the task slot is free again and the controls are usable."""
    page.source_combo.setCurrentText("Image folder")
    cam = env / "camera.json"
    cam.write_text(json.dumps({"schema_version": 1, "kind": "camera_intrinsics", **page._ensure_scene().camera.to_dict()}))
    page.context.set_calibration("camera", cam)
    missing = env / "no_such_folder"
    page.load_folder(missing)
    qtbot.waitUntil(lambda: page._task is None, timeout=20000)
    assert f"The image folder {missing} does not exist." == page.status_label.text()
    assert "ff6b6b" in page.status_label.styleSheet() and "Unexpected" not in page.status_label.text()
    assert not page._busy() and page.folder_button.isEnabled() and not page.observations
