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
def env(tmp_path, monkeypatch):
    monkeypatch.setenv("WELDSCOPE_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.setenv("WELDSCOPE_DATA_DIR", str(tmp_path / "data"))
    return tmp_path


@pytest.fixture
def page(qtbot, env):
    from app.calibrate.steps.hand_eye import HandEyePage

    ctx = AppContext()
    p = HandEyePage(ctx, sim_supersample=1)
    qtbot.addWidget(p)
    p.resize(1500, 900)
    p.show()
    qtbot.waitExposed(p)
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
    page.tabs.setCurrentIndex(1)
    qtbot.waitUntil(lambda: page._scene3d is not None, timeout=5000)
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
