"""ViewErrorChart: per-view reprojection error as a bar chart (pyqtgraph); click a bar to pick it.

    chart = ViewErrorChart()
    chart.set_errors(names, rms_px, used=[True, ...], limit_px=0.12, mean_px=0.05)
    chart.bar_clicked.connect(lambda index: ...)

Used views are blue, rejected/outlier views red, the selected view yellow; a dashed line marks
the mean and a red line the outlier limit when given.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Signal
from PySide6.QtWidgets import QVBoxLayout, QWidget


class ViewErrorChart(QWidget):
    bar_clicked = Signal(int)

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        self.plot = pg.PlotWidget(background="#202020")
        self.plot.setLabel("left", "RMS error (px)")
        self.plot.getAxis("left").enableAutoSIPrefix(False)
        self.plot.setLabel("bottom", "view")
        self.plot.showGrid(x=False, y=True, alpha=0.3)
        self.plot.setMouseEnabled(x=False, y=False)
        self.plot.setMenuEnabled(False)
        self.plot.hideButtons()
        lay.addWidget(self.plot)
        self.names: list[str] = []
        self.errors = np.zeros(0)
        self.used = np.zeros(0, bool)
        self.selected: int | None = None
        self._bars: pg.BarGraphItem | None = None
        self._lines: list = []
        self.plot.scene().sigMouseClicked.connect(self._on_click)
        self.setMinimumHeight(140)

    def set_errors(self, names: Sequence[str], rms_px: Sequence[float], used: Sequence[bool] | None = None,
                   limit_px: float | None = None, mean_px: float | None = None) -> None:
        self.names = list(names)
        self.errors = np.nan_to_num(np.asarray(rms_px, float), nan=0.0)
        self.used = np.ones(len(self.errors), bool) if used is None else np.asarray(used, bool)
        self.selected = None
        self._limit, self._mean = limit_px, mean_px
        self._redraw()

    def select(self, index: int | None) -> None:
        self.selected = index
        self._redraw()

    def brush_of(self, i: int) -> str:
        if self.selected == i:
            return "#ffd54f"
        return "#42a5f5" if self.used[i] else "#ef5350"

    def _redraw(self) -> None:
        if self._bars is not None:
            self.plot.removeItem(self._bars)
        for ln in self._lines:
            self.plot.removeItem(ln)
        self._lines = []
        n = len(self.errors)
        if n == 0:
            self._bars = None
            return
        x = np.arange(n)
        self._bars = pg.BarGraphItem(x=x, height=self.errors, width=0.7, brushes=[self.brush_of(i) for i in range(n)],
                                     pens=[pg.mkPen(None)] * n)
        self.plot.addItem(self._bars)
        if self._mean is not None:
            ln = pg.InfiniteLine(self._mean, angle=0, pen=pg.mkPen("#bdbdbd", style=pg.QtCore.Qt.PenStyle.DashLine))
            self.plot.addItem(ln)
            self._lines.append(ln)
        if self._limit is not None:
            ln = pg.InfiniteLine(self._limit, angle=0, pen=pg.mkPen("#ef5350", width=1))
            self.plot.addItem(ln)
            self._lines.append(ln)
        ax = self.plot.getAxis("bottom")
        step = max(1, n // 12)
        ax.setTicks([[(i, str(i + 1)) for i in range(0, n, step)]])
        top = max(float(self.errors.max()), self._limit or 0.0) * 1.15 or 1.0
        self.plot.setXRange(-0.6, n - 0.4, padding=0)
        self.plot.setYRange(0, top, padding=0)

    def index_at(self, x: float) -> int | None:
        """Bar index at data coordinate x, or None."""
        i = int(round(x))
        return i if 0 <= i < len(self.errors) and abs(x - i) <= 0.4 else None

    def _on_click(self, ev) -> None:
        vb = self.plot.getPlotItem().vb
        if not vb.sceneBoundingRect().contains(ev.scenePos()):
            return
        i = self.index_at(vb.mapSceneToView(ev.scenePos()).x())
        if i is not None:
            self.select(i)
            self.bar_clicked.emit(i)
