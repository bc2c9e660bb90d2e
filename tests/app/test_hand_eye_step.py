"""The hand-eye wizard page on the simulated robot cell: capture the requested poses (pose read
through the virtual controller's POSE? protocol), watch the diversity meter, solve in a worker,
see every method side by side, the 3-D view, measure the laser line behind the torch, save."""
from __future__ import annotations

import json

import numpy as np
import pytest

import app.workers as workers
from app.context import AppContext

pytestmark = pytest.mark.gl


@pytest.fixture
def page(qtbot, show_page, env):
    from app.calibrate.steps.hand_eye import HandEyePage

    ctx = AppContext()
    p = HandEyePage(ctx, sim_supersample=1)
    show_page(p, (1500, 900))
    yield p
    workers.stop_all_tasks()
    p.close()
    assert workers.live_tasks() == 0


def _capture(qtbot, page, n):
    for _ in range(n):
        before = len(page.captures)
        page.capture()
        qtbot.waitUntil(lambda: not page._busy() and len(page.captures) == before + 1, timeout=20000)


def test_step_is_registered():
    from app.registry import calibration_steps

    step = next(s for s in calibration_steps() if s.key == "hand_eye")
    assert step.order == 30 and step.depends_on == ("camera",)


def test_full_session_on_the_simulated_cell(qtbot, page, env):
    from core.calib.hand_eye import transform_error
    from core.calib.hand_eye_file import load_hand_eye

    assert page.is_sim and page.pose_source.currentText() == "Simulated controller"
    assert not page.solve_button.isEnabled()
    # Nothing done yet: a neutral hint, not a red one; the page says the simulator's intrinsics are used.
    from widgets.pose_diversity_meter import BAD

    assert BAD not in page.meter.hint_label.styleSheet()
    assert "simulator intrinsics" in page.camera_info.text()
    assert not any("Paper" in w.text() for w in page.findChildren(type(page.torch_label)))
    _capture(qtbot, page, 3)
    assert "Too few poses" in page.meter.hint
    assert not page.solve_button.isEnabled()
    _capture(qtbot, page, 9)
    assert len(page.captures) == 12 and page.meter.diversity.ok
    assert page.meter.bar_states()["score"] == "ok"
    # The pose came through the POSE? protocol and equals the controller's report of that pose.
    np.testing.assert_allclose(page.captures[5].T_base_flange, page.scene.T_reported[5], atol=1e-5)

    page.solve()
    qtbot.waitUntil(lambda: page.result is not None and not page._busy(), timeout=30000)
    res = page.result
    assert page.results_table.rowCount() == 6
    chosen = [page.results_table.item(r, 0).text() for r in range(6) if "✓" in page.results_table.item(r, 0).text()]
    assert len(chosen) == 1 and chosen[0].startswith("refined")
    assert "vs simulator truth" in page.result_label.text()
    rot, trans = transform_error(res.T_flange_cam, page.scene.robot.T_flange_cam)
    assert rot <= 0.05 and trans <= 0.2
    assert res.acceptable and page.save_button.isEnabled() and not page.save_anyway_button.isVisible()
    assert f"±{res.uncertainty.position_mm:.3f} mm" in page.result_label.text()
    # One overlay label per image (two stacked labels overlapped once the image was scaled down).
    from widgets.image_view import Text

    texts = [o for o in page.image_view.overlays() if isinstance(o, Text)]
    assert len(texts) == 1 and "corners" in texts[0].text and "px RMS" in texts[0].text
    # QA defect 6: the page at the width it gets in the main window (1600 px screen): the 3-D view
    # must not squeeze the centre, every tab title is readable, the TCP field shows its start.
    page.resize(1223, 900)  # the page's size in the main window on a 1600x1000 screen
    qtbot.wait(50)
    centre_before = page.tabs.width()
    page.tabs.setCurrentIndex(1)
    qtbot.waitUntil(lambda: page._scene3d is not None, timeout=5000)
    qtbot.wait(100)
    assert page.tabs.width() >= centre_before - 2 and page.tabs.width() >= 500, (centre_before, page.tabs.width())
    bar = page.tabs.tabBar()
    for i in range(page.tabs.count()):
        assert bar.tabRect(i).right() <= bar.width() and bar.tabRect(i).width() >= bar.fontMetrics().horizontalAdvance(
            page.tabs.tabText(i)), page.tabs.tabText(i)
    assert page.tcp_edit.cursorPosition() == 0
    table = page.results_table
    last = table.visualItemRect(table.item(table.rowCount() - 1, 0))
    assert last.bottom() <= table.viewport().height(), "the Methods table must show all six rows"
    assert {"base", "flanges", "frustums", "boards"} <= set(page._scene3d.names())
    qtbot.wait(300)
    page._scene3d.render_now()
    shot = page._scene3d.screenshot()
    import cv2

    cv2.imwrite("/tmp/hand_eye_3d.png", shot[..., ::-1])
    colourful = (shot.max(axis=2).astype(int) - shot.min(axis=2)) > 90
    assert colourful.sum() > 500  # base, axes and frustums are drawn

    page.tabs.setCurrentIndex(2)
    page.measure_torch()
    qtbot.waitUntil(lambda: page.torch_result is not None and not page._busy(), timeout=20000)
    truth = page.scene.render_torch_offset().meta["truth"]["behind_mm"]
    assert page.torch_result.behind_mm == pytest.approx(truth, abs=0.3)
    assert "mm behind the torch tip" in page.torch_label.text()
    page.grab().save("/tmp/hand_eye_page_torch.png")

    page.tabs.setCurrentIndex(0)
    page.request_table.selectRow(7)
    page.grab().save("/tmp/hand_eye_page.png")

    path = page.save()
    assert path is not None and path.exists()
    assert page.context.calibration_path("hand_eye") == path.resolve()
    cal = load_hand_eye(path)
    assert cal.pose_count == 12 and cal.torch_offset["behind_mm"] == pytest.approx(page.torch_result.behind_mm)
    np.testing.assert_allclose(cal.T_flange_tcp, page.scene.robot.T_flange_tcp, atol=1e-3)
    assert json.loads(path.read_text())["schema_version"] == 1


def test_degenerate_set_keeps_solve_disabled_and_names_the_move(qtbot, page):
    from core.calib import pose_diversity as pdv

    # Requests that only turn about the tool Z axis.
    page.requests = [pdv.PoseRequest(k, (0.0, 0.0, a), "") for k, a in enumerate((0, 30, 60, -30, -60, 90))]
    page.scene = None
    page._fill_requests()
    page._ensure_scene()
    _capture(qtbot, page, 6)
    assert not page.solve_button.isEnabled()
    assert "tool X axis by 20 deg or more" in page.meter.hint
    assert page.meter.bar_states()["score"] == "error"


def test_typed_pose_errors_are_shown(qtbot, page):
    from core.calib.robot_poses import pose_to_T

    # Changing the pose format converts what was typed (QA: it did not).
    page.format_combo.setCurrentText("kuka-abc")
    page.typed_edit.setText("900, 10, 500, 30, -20, 170")
    T = pose_to_T([900, 10, 500, 30, -20, 170], "kuka-abc")
    page.format_combo.setCurrentText("xyzquat")
    vals = [float(v) for v in page.typed_edit.text().split(",")]
    assert len(vals) == 7
    np.testing.assert_allclose(pose_to_T(vals, "xyzquat"), T, atol=1e-3)
    page.format_combo.setCurrentText("kuka-abc")
    page.pose_source.setCurrentText("Typed in")
    page.typed_edit.setText("1, 2, three")
    page.capture()
    assert "not a list of numbers" in page.status_label.text()
    page.typed_edit.setText("1,2,3,4,5")
    page.capture()
    assert "needs 6 numbers" in page.status_label.text()
    assert not page.captures


def test_import_csv_and_images(qtbot, page, tmp_path):
    from app.commands.calibrate_hand_eye import write_simulated_session

    paths = write_simulated_session(tmp_path / "sess", "abb-quat", seed=3, n_poses=6, supersample=1)
    page.format_combo.setCurrentText("abb-quat")
    page.import_session(str(paths["poses"]), str(paths["images"]))
    qtbot.waitUntil(lambda: not page._busy() and len(page.captures) == 6, timeout=30000)
    assert page.captures[0].pose_source == "file" and "Imported 6 poses" in page.status_label.text()
    assert page.meter.diversity.n_poses == 6 and not page.meter.diversity.degenerate
    assert page.solve_button.isEnabled()
    # The table lists the imported images (not requests "captured" by row order), the first is shown,
    # the progress bar is complete, and live capture waits for Clear.
    assert page.request_box.title() == "Imported poses"
    assert [page.request_table.item(r, 1).text() for r in range(6)] == [f"pose_{k:02d}.png" for k in range(1, 7)]
    assert page.progress.value() == 100 and not page.capture_button.isEnabled()
    labels = " ".join(getattr(o, "text", "") for o in page.image_view.overlays())
    assert "live view" not in labels and "pose_01.png" in labels
    page.clear_captures()
    assert not page.captures and page.request_box.title() == "Requested poses" and page.capture_button.isEnabled()


def test_untrustworthy_result_is_not_saved_with_one_click(qtbot, page, monkeypatch):
    """QA defect 3: score 288, 'Not trustworthy' in red, yet Save enabled and saving with one click."""
    from PySide6.QtWidgets import QMessageBox

    from core.calib import hand_eye as he
    from core.calib import robot_poses as rp
    from core.calib.hand_eye_file import load_hand_eye
    from core.sim.hand_eye_scene import corner_observations, make_hand_eye_scene

    scene = make_hand_eye_scene(seed=2)
    Tb, img, obj = corner_observations(scene, 0.05, np.random.default_rng(2))
    wrong = [rp.pose_to_T(rp.T_to_pose(T, "kuka-abc"), "fanuc-wpr") for T in Tb]  # wrong convention
    res = he.calibrate_hand_eye(wrong, [he.BoardView(i, o) for i, o in zip(img, obj)], scene.camera, check_poses=False)
    assert not res.acceptable
    page._solved(res)
    assert not page.save_button.isEnabled() and page.save_anyway_button.isVisible()
    assert "Not trustworthy" in page.result_label.text()
    assert page.save() is None and not page.default_path().exists()
    assert "Not saved" in page.status_label.text()
    # "Save anyway..." asks; Cancel writes nothing, Save writes a file marked not trustworthy.
    monkeypatch.setattr(QMessageBox, "exec", lambda self: QMessageBox.StandardButton.Cancel)
    page._save_anyway()
    assert not page.default_path().exists()
    monkeypatch.setattr(QMessageBox, "exec", lambda self: QMessageBox.StandardButton.Save)
    page._save_anyway()
    cal = load_hand_eye(page.default_path())
    assert not cal.acceptable and cal.problems
    # The Methods table keeps room for all six rows under the long red note.
    table = page.results_table
    assert table.visualItemRect(table.item(5, 0)).bottom() <= table.viewport().height()


def test_camera_calibration_of_another_size_is_refused(qtbot, page, env):
    """QA defect 4: camera.json for 1920x1080 with 1280x1024 images: capture and solve succeeded."""
    from core.calib.camera_file import KIND, SCHEMA_VERSION, save_camera_calibration
    from core.camera import CameraModel

    _capture(qtbot, page, 1)
    cam = CameraModel.from_sensor(size=(1920, 1080), camera_id="cam-1920")
    path = env / "cam1920.json"
    save_camera_calibration(path, {"schema_version": SCHEMA_VERSION, "kind": KIND, **cam.to_dict(), "rms_px": 0.1})
    page.context.set_calibration("camera", path)
    assert page.camera.size == (1920, 1080) and "1920x1080" in page.camera_info.text()
    page.solve()
    assert not page._busy() and page.result is None
    assert "1280x1024 px but the camera calibration was made for 1920x1080" in page.status_label.text()
    page.capture()
    qtbot.waitUntil(lambda: not page._busy(), timeout=20000)
    assert len(page.captures) == 1 and "1920x1080" in page.status_label.text()


def test_failed_task_frees_the_page_and_says_why(qtbot, page, tmp_path):
    """A pose file that does not exist: the worker's error reaches the status line (and the main
    window's status bar) in technician words, the progress bar is reset, the controls are usable."""
    shown = []
    page.context.status_message.connect(shown.append)
    page.progress.setValue(40)
    missing = tmp_path / "poses.csv"
    page.import_session(str(missing), str(tmp_path))
    qtbot.waitUntil(lambda: page._task is None, timeout=20000)
    text = page.status_label.text()
    assert str(missing) in text and "Unexpected" not in text and shown[-1] == text
    assert "e0483b" in page.status_label.styleSheet()
    assert page.progress.value() == 0 and not page._busy() and page.capture_button.isEnabled() and not page.captures
