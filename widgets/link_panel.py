"""LinkPanel: the state of the offset link at a glance (pure Qt, knows no data source).

    panel = LinkPanel()
    panel.set_stats(link.stats())       # a core.link.serial_link.LinkStats, or any object/dict
                                        # with the same field names
    panel.set_idle("not tracking")

Shows: port and framing, connection state (green connected / amber "controller not answering"
or "line blocked" / red lost, with the last error), frames sent per second, last sequence
number, controller acknowledgements (count, last acknowledged sequence, age of the last one,
times the controller went silent and frames never acknowledged), frames held / watchdog /
clamped, frames dropped, errors (write failures, disconnects, controller-reported status
errors, CRC errors on received acks), and the frame-to-serial latency p50 / p99.
``LinkPanel.summary(stats)`` gives the same state as ("ok" | "warn" | "error", text) for the
window's status bar.
"""
from __future__ import annotations

from typing import Any

from PySide6.QtWidgets import QFormLayout, QFrame, QLabel, QWidget

OK_COLOUR = "#3fbf6f"
WARN_COLOUR = "#f0b429"
BAD_COLOUR = "#e5484d"
IDLE_COLOUR = "#9aa4ad"


def _get(s: Any, name: str, default: Any = None) -> Any:
    if isinstance(s, dict):
        return s.get(name, default)
    return getattr(s, name, default)


class LinkPanel(QFrame):
    FIELDS = ("port", "state", "rate", "seq", "acks", "held", "dropped", "errors", "latency")

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("linkPanel")
        self.setFrameShape(QFrame.Shape.StyledPanel)
        form = QFormLayout(self)
        form.setContentsMargins(8, 6, 8, 6)
        self.labels: dict[str, QLabel] = {}
        titles = {"port": "Port", "state": "State", "rate": "Frames sent / s", "seq": "Last sequence",
                  "acks": "Controller acks", "held": "Held / watchdog / clamped", "dropped": "Dropped",
                  "errors": "Errors", "latency": "Frame -> serial"}
        for k in self.FIELDS:
            lab = QLabel("-")
            lab.setObjectName(f"link_{k}")
            lab.setWordWrap(True)
            self.labels[k] = lab
            form.addRow(titles[k] + ":", lab)
        self.set_idle("not tracking")

    def text(self, field: str) -> str:
        return self.labels[field].text()

    def _state(self, text: str, colour: str) -> None:
        self.labels["state"].setText(text)
        self.labels["state"].setStyleSheet(f"color: {colour}; font-weight: bold;")

    def set_idle(self, why: str = "not tracking") -> None:
        for k in self.FIELDS:
            if k != "port":
                self.labels[k].setText("-")
        self._state(why, IDLE_COLOUR)

    def set_port(self, port: str, framing: str = "") -> None:
        self.labels["port"].setText(f"{port}  ({framing})" if framing else port)

    @staticmethod
    def summary(s: Any) -> tuple[str, str]:
        """("ok" | "warn" | "error", one line) for a status bar."""
        port = _get(s, "port", "")
        if not _get(s, "connected", False):
            return "error", f"Link {port}: disconnected"
        if _get(s, "controller_silent", False):
            return "warn", f"Link {port}: controller not answering"
        if _get(s, "line_blocked", False):
            return "warn", f"Link {port}: line blocked"
        p99 = _get(s, "latency_p99_ms")
        return "ok", f"Link {port}" + (f" - p99 {p99:.0f} ms" if p99 is not None else "")

    def set_stats(self, s: Any) -> None:
        port, framing = _get(s, "port", ""), _get(s, "framing", "")
        if port:
            self.set_port(port, framing)
        if not _get(s, "connected", False):
            err = _get(s, "last_error", "") or "not connected"
            self._state(f"disconnected - {err}", BAD_COLOUR)
        elif _get(s, "controller_silent", False):
            age = _get(s, "last_ack_age_ms")
            self._state("connected - CONTROLLER NOT ANSWERING"
                        + (f" (no acknowledgement for {age / 1000:.1f} s)" if age is not None else
                           " (no acknowledgement yet)"), WARN_COLOUR)
        elif _get(s, "line_blocked", False):
            self._state("connected - LINE BLOCKED (the far end does not read)", WARN_COLOUR)
        else:
            self._state("connected", OK_COLOUR)
        self.labels["rate"].setText(f"{_get(s, 'frames_per_s', 0.0):.0f}")
        seq = _get(s, "last_seq")
        self.labels["seq"].setText("-" if seq is None else str(seq))
        ack_seq = _get(s, "last_ack_seq")
        applied = _get(s, "last_applied_um")
        silences, unacked = _get(s, "silences", 0) or 0, _get(s, "unacknowledged", 0) or 0
        self.labels["acks"].setText(f"{_get(s, 'acks', 0)}" + (f" (last {ack_seq})" if ack_seq is not None else "")
                                    + (f", torch correction {applied / 1000:+.3f} mm" if applied is not None else "")
                                    + (f"; silent {silences}x, {unacked} frames not acknowledged"
                                       if silences or unacked else ""))
        self.labels["held"].setText(f"{_get(s, 'holds', 0)} / {_get(s, 'watchdog', 0)} / {_get(s, 'clamped', 0)}")
        self.labels["dropped"].setText(f"{_get(s, 'dropped_queue', 0) + _get(s, 'dropped_disconnected', 0) + (_get(s, 'dropped_blocked', 0) or 0)}")
        errs = {"write": _get(s, "write_errors", 0), "disconnects": _get(s, "disconnects", 0),
                "controller": _get(s, "ack_status_errors", 0), "CRC": _get(s, "rx_crc_errors", 0)}
        n = sum(errs.values())
        self.labels["errors"].setText("none" if n == 0 else ", ".join(f"{k} {v}" for k, v in errs.items() if v))
        self.labels["errors"].setStyleSheet(f"color: {BAD_COLOUR};" if n else "")
        p50, p99 = _get(s, "latency_p50_ms"), _get(s, "latency_p99_ms")
        self.labels["latency"].setText("-" if p50 is None else f"p50 {p50:.1f} ms, p99 {p99:.1f} ms")
