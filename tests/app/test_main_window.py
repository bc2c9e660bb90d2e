"""The main window under Xvfb on the simulated cell: frames arrive, the 3-D view renders,
workspaces switch, Record / Stop writes a recording that replays, errors are shown, and closing
leaves no thread behind."""
from __future__ import annotations

import json

import numpy as np
import pytest
from PySide6.QtCore import Qt
from PySide6.QtGui import QImage

import app.workers as workers
from app.context import AppContext
from app.main_window import MainWindow
from app.source_runner import stop_all_readers

pytestmark = pytest.mark.gl


@pytest.fixture
def window(qtbot, show_page, env):
    ctx = AppContext()
    w = MainWindow(ctx)
    show_page(w, (1400, 900))
    yield w
    w.close()
    workers.stop_all_tasks()
    assert stop_all_readers(20000)          # a source still opening under load finishes here


def _rgb(qimg: QImage) -> np.ndarray:
    q = qimg.convertToFormat(QImage.Format.Format_RGB888)
    a = np.frombuffer(q.constBits(), np.uint8, count=q.bytesPerLine() * q.height()).reshape(q.height(), q.bytesPerLine())
    return a[:, : q.width() * 3].reshape(q.height(), q.width(), 3).astype(np.int16)


def _saturated(a: np.ndarray) -> int:
    """Pixels with strong colour (scan points, axes), not the grey background or plane."""
    return int(((a.max(axis=2) - a.min(axis=2)) > 90).sum())


def _live(w):
    return w.inspect.mode_widget("live")


def test_opens_on_sim_renders_and_closes_cleanly(qtbot, window, env):
    w = window
    assert w.current_workspace() == "inspect"
    live = _live(w)
    assert live is not None
    live.scene.render_now()
    before = _saturated(_rgb(live.scene.grab().toImage()))
    frames = []
    w.context.frame_arrived.connect(frames.append)
    w.start_source("sim")
    qtbot.waitUntil(lambda: len(frames) >= 3 and live.scan.count > 0, timeout=25000)
    assert w.runner.source_name == "sim:cell"
    assert live.image_view.image_size() == (1280, 1024)
    assert frames[-1].meta["scene"] == "cell"
    # the 3-D view shows the scan (grab of the whole window, cropped to the VTK area)
    qtbot.waitUntil(lambda: "scan" in live.scene.names(), timeout=3000)
    live.scene.render_now()
    shot = _rgb(w.grab().toImage())
    top_left = live.scene.mapTo(w, live.scene.rect().topLeft())
    area = shot[top_left.y(): top_left.y() + live.scene.height(), top_left.x(): top_left.x() + live.scene.width()]
    assert area.std() > 10
    assert _saturated(area) > before + 200, "scan points not visible in the 3-D view"
    # status bar: measured frame rate and latency
    # (the label is refreshed by the window's stats timer, after the runner has measured a rate)
    qtbot.waitUntil(lambda: w.runner.fps > 0 and w.status.fps_label.text().strip()[:1].isdigit()
                    and "fps" in w.status.fps_label.text(), timeout=5000)
    assert w.runner.latency_s is not None and w.runner.latency_s < 5
    # workspaces switch with the side bar
    for key in ("calibrate", "review", "inspect"):
        qtbot.mouseClick(w._buttons[key], Qt.MouseButton.LeftButton)
        assert w.current_workspace() == key
        assert w.stack.currentWidget() is w._pages[key]
    thread = w.runner._thread
    w.close()
    assert w.runner.live_threads() == 0
    assert thread.isFinished()
    assert workers.live_tasks() == 0
    assert live.scene.closed
    saved = json.loads((env / "config" / "settings.json").read_text())
    assert saved["values"]["source"] == "sim"
    assert saved["values"]["window_geometry"]


def test_record_stop_then_replay_from_review(qtbot, window, env):
    from core.io.recording import open_recording

    w = window
    w.start_source("sim")
    qtbot.waitUntil(lambda: w.runner.state == "running", timeout=15000)
    live = _live(w)
    shown = {}
    w.context.frame_arrived.connect(lambda f: shown.__setitem__(f.index, f))
    finished = []
    w.runner.recording_finished.connect(lambda folder, n, err: finished.append((folder, n, err)))
    qtbot.mouseClick(live.record_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.runner.recorded_frames >= 3, timeout=30000)
    assert live.stop_button.isEnabled() and not live.record_button.isEnabled()
    qtbot.mouseClick(live.stop_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: bool(finished), timeout=10000)
    folder, n, err = finished[0]
    assert err == "" and n >= 2
    assert folder.startswith(str(env / "data" / "recordings"))
    rec = open_recording(folder)
    assert len(rec) == n and rec.warnings == [] and rec.manifest["source"] == "sim:cell"
    # the recorded images are exactly the frames the source delivered (lossless), metadata too
    both = [k for k, e in enumerate(rec.entries) if e.source_index in shown]
    assert both, "no recorded frame was also displayed"
    for k in both:
        f = rec.frame(k)
        src = shown[rec.entries[k].source_index]
        np.testing.assert_array_equal(f.image, src.image)
        assert f.meta["encoder_mm"] == src.meta["encoder_mm"]
    # Review lists it (catalog + recordings folder) and replays it in Inspect
    w.show_workspace("review")
    review = w.review
    qtbot.waitUntil(lambda: any(r.path == str(rec.folder.resolve()) for r in review.rows), timeout=10000)
    row = next(r for r in review.rows if r.path == str(rec.folder.resolve()))
    assert row.indexed and row.frames == n
    assert review.select_path(row.path)
    qtbot.waitUntil(lambda: review.details is not None and review.details.get("frames") == n, timeout=10000)
    frames = []
    w.context.frame_arrived.connect(frames.append)
    review.replay_selected()
    assert w.current_workspace() == "inspect"
    qtbot.waitUntil(lambda: len(frames) >= 1 and w.runner.source_name.startswith("replay:"), timeout=10000)
    got = frames[-1]
    np.testing.assert_array_equal(got.image, rec.frame([e.index for e in rec.entries].index(got.index)).image)
    qtbot.waitUntil(lambda: live.replay_box.isVisible(), timeout=3000)


def test_source_error_is_shown_not_fatal(qtbot, window, env):
    from core.frame import Frame
    from core.io.recording import RecordingWriter

    w = window
    errors = []
    w.context.source_error.connect(errors.append)
    w.start_source("replay:/nonexistent/folder")
    qtbot.waitUntil(lambda: bool(errors), timeout=10000)
    assert "is not a folder" in errors[0]
    assert w.banner.isVisible() and "nonexistent" in w.banner.label.text()
    assert w.runner.state == "error"
    assert "error" in w.status.source_label.property("state")
    # a working source afterwards clears the banner and runs (a small recording: quick to open)
    with RecordingWriter(env / "small", "test", {}) as rec:
        for i in range(3):
            rec.append(Frame(i, i * 0.04, np.full((48, 64), 9, np.uint8)))
    w.start_source(f"replay:{env / 'small'}")
    assert not w.banner.isVisible()
    qtbot.waitUntil(lambda: w.runner.state in ("running", "ended") and w.runner.frames_shown > 0, timeout=15000)
    assert w.status.source_label.property("state") in ("ok", "warn")


def test_link_state_api_updates_status_bar(window):
    window.context.set_link_state("ok", "Link /dev/ttyS0 115200")
    assert window.status.link_label.text() == "Link /dev/ttyS0 115200"
    assert window.status.link_label.property("state") == "ok"
    window.context.set_link_state("error", "Link lost")
    assert window.status.link_label.property("state") == "error"
