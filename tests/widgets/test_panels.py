"""FiguresPanel, StatusBar and SourceSelector (plain widgets, offscreen-safe)."""
from __future__ import annotations

import math

import numpy as np

from widgets.figures_panel import FiguresPanel, format_value
from widgets.source_selector import SourceSelector, describe_spec
from widgets.status_bar import STATE_COLOURS, StatusBar


def test_format_value():
    assert format_value(None) == "\u2014" and format_value(math.nan) == "\u2014"
    assert format_value(12) == "12" and format_value(np.int64(7)) == "7"
    assert format_value(3.14159) == "3.14" and format_value(0.012345) == "0.012"
    assert format_value(1234.6) == "1235" and format_value(2.5, precision=3) == "2.500"
    assert format_value(True) == "yes" and format_value("1280x1024") == "1280x1024"


def test_figures_panel_groups(qtbot):
    p = FiguresPanel(title="Figures")
    qtbot.addWidget(p)
    p.set_figure("Latency", 12.34, "ms", precision=1)
    p.set_figures({"Sa": 1.5, "Sq": 2.0}, group="Surface", unit="um")
    assert p.value_text("Latency") == "12.3"
    assert p.value_text("Sq", "Surface") == "2.00"
    p.set_figure("Latency", 9.0, "ms", precision=1)
    assert p.value_text("Latency") == "9.0"
    assert p.groups() == ["Live", "Surface"]
    p.remove_group("Surface")
    assert p.value_text("Sa", "Surface") is None and p.groups() == ["Live"]


def test_status_bar_fields(qtbot):
    b = StatusBar()
    qtbot.addWidget(b)
    b.set_source("Simulated cell", "running")
    assert b.source_label.text() == "Source: Simulated cell" and b.source_label.property("state") == "ok"
    b.set_source("Camera 0", "error")
    assert "(error)" in b.source_label.text() and b.source_label.property("state") == "error"
    b.set_fps(24.96)
    assert b.fps_label.text().strip() == "25.0 fps"
    b.set_fps(None)
    assert b.fps_label.text() == "\u2014 fps"
    b.set_latency(0.0123)
    assert b.latency_label.text().endswith("12.3 ms")
    b.set_link("warn", "Link: no answer 120 ms")
    assert b.link_state == "warn" and STATE_COLOURS["warn"] in b.link_label.styleSheet()
    b.set_link("bogus")
    assert b.link_state == "off"
    b.set_recording(True, "10 frames")
    assert not b.recording_label.isHidden() and "REC 10 frames" in b.recording_label.text()


def test_source_selector_emits_specs(qtbot):
    s = SourceSelector(scenes=["cell", "boards"], ask_folder=lambda parent: "/data/rec1", ask_url=lambda parent: "")
    qtbot.addWidget(s)
    assert s.specs()[:2] == ["sim", "sim:boards"] and "camera:0" in s.specs()
    got = []
    s.source_requested.connect(got.append)
    s._on_activated(s.findData("__ask_folder__"))
    assert got == ["replay:/data/rec1"] and s.current_spec() == "replay:/data/rec1"
    assert "replay:/data/rec1" in s.specs()                  # now a recent replay
    s._on_activated(s.findData("__ask_url__"))               # dialog cancelled: nothing emitted
    assert got == ["replay:/data/rec1"] and s.currentData() == "replay:/data/rec1"
    s._on_activated(s.findData("camera:1"))
    assert got[-1] == "camera:1"
    s.set_current("camera:rtsp://10.0.0.5/s")                 # an ad-hoc source is shown, no signal
    assert s.currentText() == "Camera: rtsp://10.0.0.5/s" and got[-1] == "camera:1"
    assert describe_spec("sim:cell") == "Simulated cell" and describe_spec("replay:/a/b") == "Replay: b"
