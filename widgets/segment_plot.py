"""SegmentPlot: Sa and DTC per weld segment along the weld, coloured by grade (paper 000 Fig. 16).

    plot = SegmentPlot(labels=["smooth", "rough", "very rough"])
    plot.set_thresholds([265.0, 425.0])             # DTC thresholds between grades (optional)
    plot.add_segment(y0_mm, y1_mm, sa_um, dtc, grade)  # as soon as a segment is scanned
    plot.clear()

Two stacked pyqtgraph plots sharing the x axis (position along the weld, mm): Sa (um) on top,
DTC (F_crs) below with the grade thresholds as dashed lines. Each segment is a horizontal bar
over its extent with a dot at its centre, in its grade's colour. Pure Qt; no data source.
"""
from __future__ import annotations

import math

import numpy as np
import pyqtgraph as pg
from PySide6.QtWidgets import QLabel, QVBoxLayout, QWidget

GRADE_COLOURS = ["#3fbf6f", "#f0b429", "#e5484d", "#9b59b6", "#3fa9f5"]
UNGRADED = "#9aa4ad"


class SegmentPlot(QWidget):
    def __init__(self, labels: list[str] | tuple[str, ...] = ("smooth", "rough", "very rough"),
                 parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.labels = list(labels)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        self.legend = QLabel()
        self.legend.setTextFormat(pg.QtCore.Qt.TextFormat.RichText)
        lay.addWidget(self.legend)
        self.glw = pg.GraphicsLayoutWidget()
        self.glw.setBackground("#1b2026")
        lay.addWidget(self.glw, 1)
        self.p_sa = self.glw.addPlot(row=0, col=0)
        self.p_dtc = self.glw.addPlot(row=1, col=0)
        self.p_dtc.setXLink(self.p_sa)
        for p, name, unit in ((self.p_sa, "Sa", "um"), (self.p_dtc, "DTC F_crs", "")):
            p.showGrid(x=True, y=True, alpha=0.25)
            p.setLabel("left", name, units=unit or None)
            p.setMouseEnabled(x=True, y=False)
        self.p_dtc.setLabel("bottom", "position along the weld", units="mm")
        self._threshold_lines: list[pg.InfiniteLine] = []
        self.segments: list[dict] = []
        self._items: list = []
        self._update_legend()

    # ------------------------------------------------------------------ API
    def set_labels(self, labels: list[str]) -> None:
        self.labels = list(labels)
        self._update_legend()

    def set_thresholds(self, thresholds: list[float | None]) -> None:
        """DTC thresholds between adjacent grades (dashed lines)."""
        for ln in self._threshold_lines:
            self.p_dtc.removeItem(ln)
        self._threshold_lines = []
        for i, t in enumerate(thresholds):
            if t is None or not math.isfinite(t):
                continue
            ln = pg.InfiniteLine(pos=t, angle=0, pen=pg.mkPen(GRADE_COLOURS[(i + 1) % len(GRADE_COLOURS)], width=1,
                                                             style=pg.QtCore.Qt.PenStyle.DashLine))
            self.p_dtc.addItem(ln)
            self._threshold_lines.append(ln)

    def colour_of(self, grade: str | None) -> str:
        if grade is None or grade not in self.labels:
            return UNGRADED
        return GRADE_COLOURS[self.labels.index(grade) % len(GRADE_COLOURS)]

    def add_segment(self, y0_mm: float, y1_mm: float, sa_um: float, dtc: float, grade: str | None) -> None:
        """One segment's figures (NaN values are skipped)."""
        self.segments.append({"y0": y0_mm, "y1": y1_mm, "sa": sa_um, "dtc": dtc, "grade": grade})
        col = self.colour_of(grade)
        yc = 0.5 * (y0_mm + y1_mm)
        for p, v in ((self.p_sa, sa_um), (self.p_dtc, dtc)):
            if v is None or not math.isfinite(v):
                continue
            bar = pg.PlotDataItem([y0_mm, y1_mm], [v, v], pen=pg.mkPen(col, width=3))
            dot = pg.ScatterPlotItem([yc], [v], size=8, brush=pg.mkBrush(col), pen=pg.mkPen("#111"))
            p.addItem(bar)
            p.addItem(dot)
            self._items.append((p, bar))
            self._items.append((p, dot))
        self._update_legend()

    def clear(self) -> None:
        for p, it in self._items:
            p.removeItem(it)
        self._items = []
        self.segments = []
        self._update_legend()

    def values(self, key: str) -> np.ndarray:
        return np.array([s[key] for s in self.segments], float)

    # ------------------------------------------------------------------ internals
    def _update_legend(self) -> None:
        parts = []
        counts = {lab: 0 for lab in self.labels}
        for s in self.segments:
            if s["grade"] in counts:
                counts[s["grade"]] += 1
        for lab in self.labels:
            parts.append(f'<span style="color:{self.colour_of(lab)}">&#9632;</span> {lab} ({counts[lab]})')
        last = self.segments[-1] if self.segments else None
        tail = ""
        if last is not None:
            g = last["grade"] or "not graded"
            tail = (f' &nbsp;&nbsp; last segment {last["y0"]:.1f}-{last["y1"]:.1f} mm: <b style="color:'
                    f'{self.colour_of(last["grade"])}">{g}</b>')
        self.legend.setText("Grade: " + " &nbsp; ".join(parts) + tail)
