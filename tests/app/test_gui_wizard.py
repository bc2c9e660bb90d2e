"""Calibration wizard frame: page list from the registry's steps, state per step
(not done / done / stale) from the context, lazy pages, broken factories contained."""
from __future__ import annotations

import time

import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QLabel

from app.calibrate.wizard import CalibrationWizard
from app.context import AppContext
from app.registry import CalibrationStep


@pytest.fixture
def ctx(tmp_path, monkeypatch):
    monkeypatch.setenv("WELDSCOPE_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.setenv("WELDSCOPE_DATA_DIR", str(tmp_path / "data"))
    return AppContext()


def _steps(built):
    def factory(key):
        def f(context):
            built.append(key)
            return QLabel(f"page {key}")
        return f

    def broken(context):
        raise RuntimeError("camera driver missing")

    return [
        CalibrationStep("camera", "Camera intrinsics", 10, factory("camera")),
        CalibrationStep("light_plane", "Laser light plane", 20, factory("light_plane"), depends_on=("camera",)),
        CalibrationStep("hand_eye", "Hand-eye", 30, broken, depends_on=("camera",)),
    ]


def test_states_follow_calibrations(qtbot, ctx, tmp_path):
    built = []
    wiz = CalibrationWizard(ctx, steps=_steps(built))
    qtbot.addWidget(wiz)
    assert wiz.states() == {"camera": "not done", "light_plane": "not done", "hand_eye": "not done"}
    assert "Not done" in wiz.step_list.item(0).text()
    cam = tmp_path / "camera.json"
    cam.write_text("{}")
    lp = tmp_path / "light_plane.json"
    lp.write_text("{}")
    ctx.set_calibration("camera", cam)
    time.sleep(0.01)
    ctx.set_calibration("light_plane", lp)
    assert wiz.states()["camera"] == "done" and wiz.states()["light_plane"] == "done"
    assert "Done" in wiz.step_list.item(1).text()
    # re-calibrating the camera makes the light plane stale (it was computed with the old camera)
    time.sleep(0.01)
    ctx.set_calibration("camera", cam)
    assert wiz.states()["light_plane"] == "stale"
    assert "Stale" in wiz.step_list.item(1).text()
    assert wiz.step_list.item(1).data(Qt.ItemDataRole.UserRole + 1) == "stale"
    # the state agrees with the context's own rule
    assert wiz.states()["light_plane"] == ctx.step_state("light_plane", ("camera",))


def test_pages_built_lazily_and_errors_contained(qtbot, ctx):
    built = []
    wiz = CalibrationWizard(ctx, steps=_steps(built))
    qtbot.addWidget(wiz)
    assert built == ["camera"]                 # the first step is shown, the others not built
    assert wiz.current_step() == "camera"
    qtbot.mouseClick(wiz.next_button, Qt.MouseButton.LeftButton)
    assert wiz.current_step() == "light_plane" and built == ["camera", "light_plane"]
    assert wiz.select_step("hand_eye")
    page = wiz.pages.currentWidget()
    assert "could not be opened" in page.findChild(QLabel, "placeholderText").text()
    assert not wiz.next_button.isEnabled()
    assert not wiz.select_step("nope")
    assert wiz.title.text().startswith("3.")


def test_no_steps_placeholder(qtbot, ctx):
    wiz = CalibrationWizard(ctx, steps=[])
    qtbot.addWidget(wiz)
    assert wiz.pages.currentWidget() is wiz._empty
    assert "No calibration steps" in wiz._empty.findChild(QLabel, "placeholderText").text()
    assert not wiz.next_button.isEnabled()
