"""Inspect > Seam tracking: track the simulated K-TIG cell through the simulated controller
(real pty), see the stages, the plot and the link panel, record, and stop every thread."""
from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest

from app.context import AppContext
from app.registry import inspect_modes


@pytest.fixture
def page(qtbot, show_page, tmp_path, monkeypatch):
    monkeypatch.setenv("WELDSCOPE_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.setenv("WELDSCOPE_DATA_DIR", str(tmp_path / "data"))
    ctx = AppContext()
    mode = {m.key: m for m in inspect_modes()}["seam"]
    w = mode.factory(ctx)
    show_page(w, (1500, 800))
    threads_before = {t.ident for t in threading.enumerate()}
    yield ctx, w
    w.shutdown()
    qtbot.wait(50)
    left = [t for t in threading.enumerate() if t.ident not in threads_before and t.is_alive()
            and t.name.startswith(("tracking", "offset-link", "virtual-controller", "recorder"))]
    assert not left, f"threads outlived the page: {[t.name for t in left]}"


def test_mode_is_registered():
    m = {m.key: m for m in inspect_modes()}
    assert m["seam"].order == 20 and m["seam"].title == "Seam tracking"


class FakeRunner:
    """Stands in for the main window's source runner (the window's own source)."""

    def __init__(self) -> None:
        self.spec, self.closed = "sim", 0

    def close_source(self) -> None:
        self.closed += 1
        self.spec = ""

    def open(self, spec: str) -> None:
        self.spec = spec


def test_idle_page_plot_axes_and_labels(qtbot, page):
    ctx, w = page
    w.grab().save("/tmp/seam_idle.png")
    ax = w.plot.p_dev.getAxis("left")
    assert ax.labelString().count("mm") == 1 and "mmm" not in ax.labelString()  # no SI prefix on mm
    assert not ax.autoSIPrefix
    lo, hi = w.plot.p_dev.viewRange()[1]
    assert -3.0 <= lo < 0 < hi <= 3.0  # the idle view spans the offset limit, not +/- 400
    for cb in w.stage_boxes.values():  # no stage label cut off
        assert cb.isVisible() and cb.width() >= cb.sizeHint().width(), (cb.text(), cb.width(), cb.sizeHint())
    assert "Tracking source" in [lab.text() for lab in w.findChildren(type(w.figures))]


def test_track_shows_stages_plot_and_link_then_records(qtbot, page):
    from PySide6.QtCore import Qt

    ctx, w = page
    runner = FakeRunner()
    ctx._source_runner = runner
    requested = []
    ctx.source_changed.connect(requested.append)
    for cb in w.stage_boxes.values():
        cb.setChecked(True)
    assert w.source_box.currentData() == "sim:ktig" and w.port_box.currentText() == "Simulated controller"
    qtbot.mouseClick(w.track_btn, Qt.MouseButton.LeftButton)  # the technician presses Track
    assert w.session is not None
    assert w.track_btn.isChecked() and w.track_btn.text() == "Stop"
    # the window's own source is paused while tracking (and said so), resumed afterwards
    assert runner.closed == 1 and "paused" in w.status.text()
    qtbot.waitUntil(lambda: w.plot.count >= 12, timeout=30000)
    qtbot.waitUntil(lambda: w._last_shown is not None and w._last_shown[0].stages is not None, timeout=10000)
    res, frame = w._last_shown
    ov = w.overlays_for(res)
    kinds = {type(o).__name__ for o in ov}
    assert {"Rect", "Points", "Polyline", "Text"} <= kinds
    # the seam point drawn where the pipeline found it, and that is where the simulator put it
    if res.valid:
        u, v = frame.meta["truth"]["seam_uv_px"]
        assert abs(res.seam_u_px - u) < 1.5
    qtbot.waitUntil(lambda: w.link_panel.text("state") == "connected", timeout=5000)
    qtbot.waitUntil(lambda: w.link_panel.text("acks") not in ("-", "0"), timeout=5000)
    assert w.link_panel.text("seq") != "-"
    # record a few frames
    w.record_btn.setChecked(True)
    qtbot.waitUntil(lambda: w.plot.count >= 20, timeout=30000)
    w.grab().save("/tmp/seam_mode.png")
    assert w.link_panel.text("state") == "connected"
    assert ctx.link_state[0] == "ok" and "Link" in ctx.link_state[1]
    w.record_btn.setChecked(False)
    folder = w._recording_folder
    assert folder is not None and (folder / "manifest.json").exists()
    events = [json.loads(line) for line in (folder / "events" / "link.jsonl").read_text().splitlines()]
    sent = [e for e in events if e["event"] == "sent"]
    assert sent and all("seq" in e and "flags" in e for e in sent)
    seam = (folder / "events" / "seam.jsonl").read_text().splitlines()
    assert len(seam) >= 1
    w.stop_tracking()
    assert w.session is None and w.link is None and not w.track_btn.isChecked()
    assert requested == ["sim"] and ctx.link_state[0] == "off"  # the window's source is back
    d = w.plot.data()
    valid = d[~np.isnan(d[:, 1])]
    assert len(valid) >= 5
    # the plotted deviation follows the simulator's truth
    ok = ~np.isnan(valid[:, 3])
    assert np.median(np.abs(valid[ok, 1] - valid[ok, 3])) < 0.05


def test_link_panel_shows_a_silent_controller_and_a_blocked_line(qtbot):
    from widgets.link_panel import LinkPanel

    p = LinkPanel()
    qtbot.addWidget(p)
    base = {"port": "/dev/ttyS0", "framing": "binary", "connected": True, "acks": 120, "last_ack_seq": 119}
    p.set_stats({**base, "controller_silent": True, "last_ack_age_ms": 1500.0, "silences": 1})
    assert "NOT ANSWERING" in p.text("state") and "1.5 s" in p.text("state")
    assert LinkPanel.summary({**base, "controller_silent": True})[0] == "warn"
    p.set_stats({**base, "silences": 1, "unacknowledged": 78})
    assert p.text("state") == "connected" and "78 frames not acknowledged" in p.text("acks")
    p.set_stats({**base, "line_blocked": True, "dropped_blocked": 5})
    assert "LINE BLOCKED" in p.text("state") and p.text("dropped") == "5"
    assert LinkPanel.summary({**base, "connected": False})[0] == "error"


def test_a_bad_port_is_reported_and_tracking_still_runs(qtbot, page, tmp_path):
    ctx, w = page
    assert w.start_tracking("sim:ktig", port=str(tmp_path / "no-such-port"))
    qtbot.waitUntil(lambda: w.plot.count >= 3, timeout=30000)
    qtbot.waitUntil(lambda: w.link_panel.text("state").startswith("disconnected"), timeout=5000)
    assert "cannot open" in w.link_panel.text("state")
    w.stop_tracking()


def test_label_real_frames_by_clicking_and_train(qtbot, page):
    import app.workers as workers
    from core.seam.model_file import load_model
    from core.sim.ktig import KtigScene

    ctx, w = page
    lp = w.label_page
    w.tabs.setCurrentWidget(lp)
    scene = KtigScene(seed=31)
    f1, f2 = scene.render(300), KtigScene(seed=31, no_seam=[(0, 1e9)]).render(310)
    lp.add_image(f1.image)
    u, v = f1.meta["truth"]["seam_uv_px"]
    lp.view.clicked.emit(u, v)                 # the technician clicks the seam point
    lp.add_image(f2.image)
    lp.mark_no_seam()
    saved = json.loads(lp.labels_path.read_text())
    assert saved["schema_version"] == 1 and len(saved["frames"]) == 2
    assert saved["frames"][0]["seam_u_px"] == pytest.approx(u, abs=0.01) and saved["frames"][0]["labelled"]
    assert saved["frames"][1]["seam_u_px"] is None and saved["frames"][1]["labelled"]
    assert (lp.folder / saved["frames"][0]["image"]).exists()
    lp.show_index(0)
    w.grab().save("/tmp/seam_label.png")
    lp.sim_frames.setValue(0)                  # the two labelled frames only (fast)
    lp.train()
    qtbot.waitUntil(lambda: lp.train_btn.isEnabled(), timeout=60000)
    assert workers.stop_all_tasks() and workers.live_tasks() == 0
    path = ctx.settings.get("seam_model")
    assert path and Path(path).exists(), lp.info.text()
    m = load_model(path)
    assert m.report["positives"] >= 5 and m.report["data"]["labelled_frames"] == 2
