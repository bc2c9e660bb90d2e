"""StatusBar: the main window's bottom line: source, frame rate, latency, link, recording.

    bar = StatusBar()
    bar.set_source("sim:cell", state="running")      # state colours the source pill
    bar.set_fps(24.8); bar.set_latency(0.012)        # seconds -> shown in ms
    bar.set_link("ok", "Link COM3 115200")           # "ok" | "warn" | "error" | "off"
    bar.set_recording(True, "312 frames")
    bar.show_message("Saved camera.json", 5000)

Each field is a permanent QLabel with an object name (``statusSource``, ``statusFps``,
``statusLatency``, ``statusLink``, ``statusRecording``) so the stylesheet and tests find it;
the state is also in the label's ``state`` dynamic property (used by the stylesheet).
"""
from __future__ import annotations

import math

from PySide6.QtWidgets import QLabel, QStatusBar, QWidget

STATE_COLOURS = {"ok": "#2e9d4f", "warn": "#d49a00", "error": "#c8372d", "off": "#5c6670"}
_SOURCE_STATE = {"running": "ok", "opening": "warn", "ended": "warn", "error": "error", "idle": "off"}


def _pill(label: QLabel, state: str) -> None:
    colour = STATE_COLOURS.get(state, STATE_COLOURS["off"])
    label.setProperty("state", state)
    label.setStyleSheet(f"QLabel {{ background: {colour}; color: white; border-radius: 4px; "
                        f"padding: 2px 10px; font-weight: 600; }}")


class StatusBar(QStatusBar):
    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("statusBar")
        self.setSizeGripEnabled(False)
        self.source_label = self._add("statusSource", "Source: none", "The active frame source")
        self.fps_label = self._add("statusFps", "\u2014 fps", "Frames per second delivered by the source")
        self.latency_label = self._add("statusLatency", "latency \u2014",
                                       "Processing latency: time from frame capture to display")
        self.link_label = self._add("statusLink", "Link: off", "Offset link to the robot controller")
        self.recording_label = self._add("statusRecording", "", "Recording")
        self.recording_label.hide()
        _pill(self.source_label, "off")
        _pill(self.link_label, "off")
        self.link_state = "off"

    def _add(self, name: str, text: str, tip: str) -> QLabel:
        lab = QLabel(text)
        lab.setObjectName(name)
        lab.setToolTip(tip)
        self.addPermanentWidget(lab)
        return lab

    def set_source(self, name: str, state: str = "running") -> None:
        self.source_label.setText(f"Source: {name or 'none'}" + ("" if state == "running" else f" ({state})"))
        _pill(self.source_label, _SOURCE_STATE.get(state, "off"))

    def set_fps(self, fps: float | None) -> None:
        ok = fps is not None and math.isfinite(fps) and fps > 0
        self.fps_label.setText(f"{fps:5.1f} fps" if ok else "\u2014 fps")

    def set_latency(self, seconds: float | None) -> None:
        ok = seconds is not None and math.isfinite(seconds)
        self.latency_label.setText(f"latency {seconds * 1000:5.1f} ms" if ok else "latency \u2014")

    def set_link(self, state: str, text: str = "") -> None:
        """``state``: "ok", "warn", "error" or "off"; ``text`` replaces the default label."""
        self.link_state = state if state in STATE_COLOURS else "off"
        self.link_label.setText(text or f"Link: {state}")
        _pill(self.link_label, self.link_state)

    def set_recording(self, on: bool, text: str = "") -> None:
        self.recording_label.setVisible(on)
        if on:
            self.recording_label.setText(f"\u25cf REC {text}".strip())
            _pill(self.recording_label, "error")

    def show_message(self, text: str, timeout_ms: int = 8000) -> None:
        self.showMessage(text, timeout_ms)
