"""ScanReport: the roughness report of a scan (ISO 25178 figures, DTC, Tamura, grade) as a panel.

    panel = ScanReport()
    panel.set_report(report_dict)     # the dict of core.io.scan_session.analyse_heightmap / report.json
    panel.value_text("Sa_um")         # "12.3" (what is displayed)
    panel.clear("No report")

Shows the overall grade as a coloured badge (colours as ``widgets.segment_plot``: the grading's
labels in order), the basis of the grade ("roughest of 12 segments"), the count of segments per
grade, the figures of the whole map with their units, the settings they were computed with
(cut-off, evaluated area, spacing, share of measured points) and, in amber, why a scan was not
graded. Pure Qt; it knows nothing about files.
"""
from __future__ import annotations

import math
from typing import Any

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QFrame, QGridLayout, QHBoxLayout, QLabel, QVBoxLayout, QWidget

from widgets.segment_plot import GRADE_COLOURS, UNGRADED

#: (key in report["figures"], label, unit, format)
FIGURES = (
    ("Sa_um", "Sa", "\u00b5m", "height"), ("Sq_um", "Sq", "\u00b5m", "height"),
    ("Sz_um", "Sz", "\u00b5m", "height"), ("Sp_um", "Sp", "\u00b5m", "height"),
    ("Sv_um", "Sv", "\u00b5m", "height"), ("Ssk", "Ssk", "", "{:.2f}"),
    ("Sku", "Sku", "", "{:.2f}"), ("Sdq", "Sdq", "", "{:.3f}"),
    ("Sdr_percent", "Sdr", "%", "{:.2f}"), ("dtc", "DTC F_crs", "px^2.5", "{:.0f}"),
    ("tamura", "Tamura", "px", "{:.2f}"),
)
TOOLTIPS = {
    "Sa_um": "Arithmetic mean height of the roughness surface (ISO 25178-2)",
    "Sq_um": "Root-mean-square height", "Sz_um": "Maximum height (Sp + Sv)", "Sp_um": "Maximum peak height",
    "Sv_um": "Maximum pit depth", "Ssk": "Skewness (0 for symmetric heights)",
    "Sku": "Kurtosis (3 for Gaussian heights)", "Sdq": "Root-mean-square gradient",
    "Sdr_percent": "Developed interfacial area ratio",
    "dtc": "Dynamic texture coarseness F_crs (paper 000): lateral size of the texture, px^2.5",
    "tamura": "Tamura coarseness: mean best window size, px",
}


def _fmt(v: Any, how: str) -> str:
    if v is None or not isinstance(v, (int, float)) or not math.isfinite(v):
        return "\u2014"
    if how == "height":
        a = abs(v)
        return f"{v:.0f}" if a >= 100 else f"{v:.1f}" if a >= 10 else f"{v:.2f}"
    return how.format(v)


class ScanReport(QWidget):
    """See the module docstring."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.report: dict[str, Any] | None = None
        outer = QVBoxLayout(self)
        outer.setContentsMargins(0, 0, 0, 0)
        box = QFrame()
        box.setObjectName("figureGroup")
        outer.addWidget(box)
        lay = QVBoxLayout(box)
        lay.setContentsMargins(12, 10, 12, 10)
        lay.setSpacing(6)
        head = QHBoxLayout()
        title = QLabel("Roughness")
        title.setObjectName("panelTitle")
        head.addWidget(title)
        head.addStretch(1)
        self.grade_badge = QLabel("\u2014")
        self.grade_badge.setObjectName("stateBadge")
        self.grade_badge.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.grade_badge.setMinimumWidth(110)
        head.addWidget(self.grade_badge)
        lay.addLayout(head)
        self.basis_label = QLabel("")
        self.basis_label.setObjectName("figureUnit")
        self.basis_label.setWordWrap(True)
        lay.addWidget(self.basis_label)

        grid = QGridLayout()
        grid.setHorizontalSpacing(8)
        grid.setVerticalSpacing(2)
        self._values: dict[str, QLabel] = {}
        half = (len(FIGURES) + 1) // 2
        for i, (key, name, unit, _how) in enumerate(FIGURES):
            r, c = (i, 0) if i < half else (i - half, 3)
            n = QLabel(name)
            n.setObjectName("figureName")
            v = QLabel("\u2014")
            v.setObjectName("figureValue")
            v.setAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
            v.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
            u = QLabel(unit)
            u.setObjectName("figureUnit")
            for w in (n, v, u):
                w.setToolTip(TOOLTIPS.get(key, ""))
            grid.addWidget(n, r, c)
            grid.addWidget(v, r, c + 1)
            grid.addWidget(u, r, c + 2)
            self._values[key] = v
        grid.setColumnStretch(1, 1)
        grid.setColumnStretch(4, 1)
        grid.setColumnMinimumWidth(2, 44)
        lay.addLayout(grid)
        self.settings_label = QLabel("")
        self.settings_label.setObjectName("figureUnit")
        self.settings_label.setWordWrap(True)
        lay.addWidget(self.settings_label)
        self.note_label = QLabel("")
        self.note_label.setWordWrap(True)
        self.note_label.setStyleSheet("color: #ffcc66; background: transparent;")
        self.note_label.hide()
        lay.addWidget(self.note_label)
        lay.addStretch(1)
        self.clear()

    # ------------------------------------------------------------------ API
    def clear(self, message: str = "No report") -> None:
        self.report = None
        for v in self._values.values():
            v.setText("\u2014")
        self._set_badge(message if len(message) < 18 else "no report", UNGRADED)
        self.basis_label.setText(message if len(message) >= 18 else "")
        self.settings_label.setText("")
        self.note_label.hide()

    def set_report(self, report: dict[str, Any] | None) -> None:
        """Show ``report`` (None: clear)."""
        if not report:
            self.clear()
            return
        self.report = report
        fig = report.get("figures") or {}
        for key, _name, _unit, how in FIGURES:
            self._values[key].setText(_fmt(fig.get(key), how))
        g = report.get("grade")
        labels = list((report.get("grading") or {}).get("labels") or [])
        if g:
            col = GRADE_COLOURS[labels.index(g) % len(GRADE_COLOURS)] if g in labels else UNGRADED
            self._set_badge(g.upper(), col)
        else:
            self._set_badge("NOT GRADED", UNGRADED)
        counts = report.get("grade_counts") or {}
        n_seg = len(report.get("segments") or [])
        parts = []
        if report.get("grade_basis"):
            parts.append(f"grade: {report['grade_basis']}")
        if counts and any(counts.values()):
            parts.append("segments: " + " \u00b7 ".join(f"{lab} {counts.get(lab, 0)}" for lab in labels or counts))
        elif n_seg:
            parts.append(f"{n_seg} segments")
        self.basis_label.setText("\n".join(parts))
        s = report.get("settings") or {}
        bits = [f"cut-off {report.get('cutoff_mm', s.get('cutoff_x_mm', 0)):g} mm"]
        if s.get("evaluated_shape"):
            ev = s["evaluated_shape"]
            bits.append(f"evaluated {ev[1]} \u00d7 {ev[0]} points")
        if s.get("margin_px"):
            bits.append(f"edges cropped {s['margin_px'][1]} / {s['margin_px'][0]} points")
        if s.get("dx_mm"):
            bits.append(f"spacing {s['dx_mm']:g} \u00d7 {s['dy_mm']:g} mm")
        vf = report.get("valid_fraction")
        if isinstance(vf, (int, float)):
            bits.append(f"{100 * vf:.1f} % measured")
        if report.get("length_mm") is not None:
            bits.append(f"{report['length_mm']:.1f} \u00d7 {report.get('width_mm', 0):.1f} mm")
        self.settings_label.setText(", ".join(bits))
        note = (report.get("grading") or {}).get("note") or ""
        self.note_label.setText(note)
        self.note_label.setVisible(bool(note))

    def value_text(self, key: str) -> str:
        """The displayed text of figure ``key`` (e.g. "Sa_um")."""
        return self._values[key].text()

    def grade_text(self) -> str:
        return self.grade_badge.text()

    # ------------------------------------------------------------------ internals
    def _set_badge(self, text: str, colour: str) -> None:
        self.grade_badge.setText(text)
        self.grade_badge.setStyleSheet(f"background: {colour}; color: #111418;" if colour != UNGRADED
                                       else f"background: {colour}; color: #ffffff;")
