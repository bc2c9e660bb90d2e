"""LinkPanel: the state of the offset link at a glance (pure Qt, knows no data source).

    panel = LinkPanel()
    panel.set_stats(link.stats())       # a core.link.serial_link.LinkStats, or any object/dict
                                        # with the same field names
    panel.set_idle("not tracking")

Shows: port and framing, connection state (green connected / red lost, with the last error),
frames sent per second, last sequence number, controller acknowledgements (count and last
acknowledged sequence), frames held / watchdog / clamped, frames dropped, errors (write
failures, disconnects, controller-reported status errors, CRC errors on received acks), and the
frame-to-serial latency p50 / p99.
"""
from __future__ import annotations

from typing import Any

from PySide6.QtWidgets import QFormLayout, QFrame, QLabel, QWidget

OK_COLOUR = "#3fbf6f"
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

    def set_stats(self, s: Any) -> None:
        port, framing = _get(s, "port", ""), _get(s, "framing", "")
        if port:
            self.set_port(port, framing)
        if _get(s, "connected", False):
            self._state("connected", OK_COLOUR)
        else:
            err = _get(s, "last_error", "") or "not connected"
            self._state(f"disconnected - {err}", BAD_COLOUR)
        self.labels["rate"].setText(f"{_get(s, 'frames_per_s', 0.0):.0f}")
        seq = _get(s, "last_seq")
        self.labels["seq"].setText("-" if seq is None else str(seq))
        ack_seq = _get(s, "last_ack_seq")
        applied = _get(s, "last_applied_um")
        self.labels["acks"].setText(f"{_get(s, 'acks', 0)}" + (f" (last {ack_seq})" if ack_seq is not None else "")
                                    + (f", torch correction {applied / 1000:+.3f} mm" if applied is not None else ""))
        self.labels["held"].setText(f"{_get(s, 'holds', 0)} / {_get(s, 'watchdog', 0)} / {_get(s, 'clamped', 0)}")
        self.labels["dropped"].setText(f"{_get(s, 'dropped_queue', 0) + _get(s, 'dropped_disconnected', 0)}")
        errs = {"write": _get(s, "write_errors", 0), "disconnects": _get(s, "disconnects", 0),
                "controller": _get(s, "ack_status_errors", 0), "CRC": _get(s, "rx_crc_errors", 0)}
        n = sum(errs.values())
        self.labels["errors"].setText("none" if n == 0 else ", ".join(f"{k} {v}" for k, v in errs.items() if v))
        self.labels["errors"].setStyleSheet(f"color: {BAD_COLOUR};" if n else "")
        p50, p99 = _get(s, "latency_p50_ms"), _get(s, "latency_p99_ms")
        self.labels["latency"].setText("-" if p50 is None else f"p50 {p50:.1f} ms, p99 {p99:.1f} ms")
