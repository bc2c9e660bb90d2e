"""DeviationPlot: live seam deviation against travel, with confidence and holds (pyqtgraph).

    plot = DeviationPlot()
    plot.add(travel_mm, deviation_mm_or_None, confidence, truth_mm=None)   # any thread? no: GUI thread
    plot.clear()

Top plot: the deviation sent (mm, seam minus torch, + = image right) as a line with dots,
frames held as red ticks on the zero line, and the simulator's truth (when known) as a dashed
grey line. Bottom plot (x linked): the per-frame confidence 0..1 with the hold threshold.
Points are buffered and drawn at most ``max_fps`` times a second, so a 100 frames/s stream
costs the GUI little; the last ``history`` points are kept.
"""
from __future__ import annotations

import collections

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QTimer
from PySide6.QtWidgets import QVBoxLayout, QWidget

VALID_COLOUR = "#35d0ff"
HOLD_COLOUR = "#ff4d4d"
TRUTH_COLOUR = "#9aa4ad"
CONF_COLOUR = "#f0b429"


class DeviationPlot(QWidget):
    def __init__(self, parent: QWidget | None = None, history: int = 6000, min_confidence: float = 0.5,
                 max_fps: float = 20.0, x_label: str = "travel (mm)") -> None:
        super().__init__(parent)
        self._buf: collections.deque = collections.deque(maxlen=history)
        self._dirty = False
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        self.glw = pg.GraphicsLayoutWidget()
        self.glw.setBackground("#1b2026")
        lay.addWidget(self.glw)
        self.p_dev = self.glw.addPlot(row=0, col=0)
        self.p_conf = self.glw.addPlot(row=1, col=0)
        self.glw.ci.layout.setRowStretchFactor(0, 3)
        self.glw.ci.layout.setRowStretchFactor(1, 1)
        self.p_conf.setXLink(self.p_dev)
        self.p_dev.setLabel("left", "deviation (mm)")
        for ax in ("left", "bottom"):  # values are mm already: no SI prefix ("mmm"), no rescaling
            self.p_dev.getAxis(ax).enableAutoSIPrefix(False)
            self.p_conf.getAxis(ax).enableAutoSIPrefix(False)
        self.p_dev.showGrid(x=True, y=True, alpha=0.25)
        self.p_dev.addLegend(offset=(8, 8))
        self.p_conf.setLabel("left", "confidence")
        self.p_conf.setLabel("bottom", x_label)
        self.p_conf.setYRange(0, 1.05)
        self.p_conf.showGrid(x=True, y=True, alpha=0.25)
        self.truth = self.p_dev.plot([], [], pen=pg.mkPen(TRUTH_COLOUR, width=1, style=pg.QtCore.Qt.PenStyle.DashLine),
                                     name="truth (simulator)")
        self.curve = self.p_dev.plot([], [], pen=pg.mkPen(VALID_COLOUR, width=1.5), symbol="o", symbolSize=3,
                                     symbolBrush=VALID_COLOUR, symbolPen=None, name="sent", connect="finite")
        self.holds = self.p_dev.plot([], [], pen=None, symbol="t", symbolSize=7, symbolBrush=HOLD_COLOUR,
                                     symbolPen=None, name="held")
        self.p_dev.addLine(y=0, pen=pg.mkPen("#5a6570", width=1))
        self.conf = self.p_conf.plot([], [], pen=pg.mkPen(CONF_COLOUR, width=1.2))
        self.threshold = self.p_conf.addLine(y=min_confidence, pen=pg.mkPen(HOLD_COLOUR, width=1,
                                                                                style=pg.QtCore.Qt.PenStyle.DotLine))
        self._idle_range()
        self._timer = QTimer(self)
        self._timer.timeout.connect(self._redraw)
        self._timer.start(int(1000 / max_fps))

    # ------------------------------------------------------------------ data
    def add(self, x: float, deviation_mm: float | None, confidence: float, truth_mm: float | None = None) -> None:
        """One frame: ``deviation_mm`` None = held."""
        self._buf.append((float(x), np.nan if deviation_mm is None else float(deviation_mm), float(confidence),
                          np.nan if truth_mm is None else float(truth_mm)))
        self._dirty = True

    def _idle_range(self) -> None:
        """Without data: the offset limit's range (+/- 2.5 mm) over the first 50 mm of travel."""
        self.p_dev.setYRange(-2.6, 2.6, padding=0)
        self.p_dev.setXRange(0.0, 50.0, padding=0)

    def clear(self) -> None:
        self._buf.clear()
        self._dirty = True
        self._redraw()
        self._idle_range()

    def set_min_confidence(self, value: float) -> None:
        self.threshold.setValue(value)

    def data(self) -> np.ndarray:
        """(N, 4) array of (x, deviation or nan, confidence, truth or nan)."""
        return np.array(self._buf, float).reshape(-1, 4)

    @property
    def count(self) -> int:
        return len(self._buf)

    def _redraw(self) -> None:
        if not self._dirty:
            return
        self._dirty = False
        d = self.data()
        if d.size == 0:
            for c in (self.curve, self.holds, self.truth, self.conf):
                c.setData([], [])
            return
        x, dev, conf, truth = d.T
        self.p_dev.enableAutoRange()
        if np.isnan(dev).all():
            self.curve.setData([], [])
        else:
            self.curve.setData(x, dev)
        held = np.isnan(dev)
        self.holds.setData(x[held], np.zeros(int(held.sum())))
        ok = ~np.isnan(truth)
        self.truth.setData(x[ok], truth[ok])
        self.conf.setData(x, conf)

    def stop(self) -> None:
        self._timer.stop()
