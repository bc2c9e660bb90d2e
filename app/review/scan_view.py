"""The Review page's view of one stored scan session (``core.io.scan_session``).

Shows the scan in a 3-D view coloured by height (or by local coarseness S_best when the report
has it) with repaired points in red, the height map as an image (the weld left to right), the
roughness report (``widgets.scan_report.ScanReport``) and Sa / DTC per segment
(``widgets.segment_plot.SegmentPlot``). Actions: *Re-analyse* at another cut-off (saved in the
session), *Export X3P...*, *Export CSV...*. Loading, analysis and export run in
``app.workers.run_task``; the GUI thread only hands arrays to the views. The 3-D view is built the
first time a scan is shown (VTK needs a display).
"""
from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtWidgets import (QComboBox, QDoubleSpinBox, QFileDialog, QFrame, QHBoxLayout, QLabel, QPushButton,
                               QScrollArea, QSplitter, QVBoxLayout, QWidget)

from app.review.scan_load import ScanViewData, export_heightmap, load_scan_view, reanalyse
from app.workers import run_task
from widgets.image_view import ImageView
from widgets.scan_report import ScanReport
from widgets.segment_plot import SegmentPlot

log = logging.getLogger(__name__)

REPAIRED_COLOUR = "#ff3030"
PENDING_COLOUR = "#8a949e"
Z_SCALES = ("auto", "1", "2", "5", "10", "20", "50", "100")


def auto_z_scale(xyz: np.ndarray) -> float:
    """Height exaggeration so a flat specimen still shows its relief: heights to ~12 % of the
    larger lateral extent, rounded to 1 / 2 / 5 x 10^n, at most 200; 1 when the relief is visible."""
    if len(xyz) < 2:
        return 1.0
    lo, hi = np.percentile(xyz, [1, 99], axis=0)
    span_xy = float(max(hi[0] - lo[0], hi[1] - lo[1]))
    span_z = float(hi[2] - lo[2])
    if span_z <= 0 or span_xy <= 0 or span_z >= 0.05 * span_xy:
        return 1.0
    k = 0.12 * span_xy / span_z
    e = 10 ** math.floor(math.log10(k))
    nice = max(m * e for m in (1, 2, 5) if m * e <= k)
    return float(min(max(nice, 1.0), 200.0))


class ScanView(QWidget):
    """See the module docstring. Signals carry the session folder."""

    loaded = Signal(str)
    failed = Signal(str)
    reanalysed = Signal(str)
    exported = Signal(str)

    def __init__(self, context: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.context = context
        self.data: ScanViewData | None = None
        self.folder: str | None = None
        self.scene = None           # widgets.scene3d.Scene3D, built on first use
        self.z_scale = 1.0
        self._request = 0
        self._busy = False
        self._tasks: list[Any] = []

        lay = QVBoxLayout(self)
        lay.setContentsMargins(8, 8, 8, 6)
        lay.setSpacing(6)
        head = QHBoxLayout()
        self.title = QLabel("Scan")
        self.title.setObjectName("panelTitle")
        self.title.setWordWrap(True)
        head.addWidget(self.title, 1)
        self.x3p_button = QPushButton("Export X3P\u2026")
        self.x3p_button.setToolTip("Save the height map as ISO 25178-72 X3P (MountainsMap, Gwyddion, surfalize)")
        self.csv_button = QPushButton("Export CSV\u2026")
        self.csv_button.setToolTip("Save the height map as CSV (heights in mm, one row per line, spacing in the header)")
        head.addWidget(self.x3p_button)
        head.addWidget(self.csv_button)
        lay.addLayout(head)
        self.caption = QLabel("")
        self.caption.setObjectName("pageSubtitle")
        self.caption.setWordWrap(True)
        lay.addWidget(self.caption)
        self.problems_label = QLabel("")
        self.problems_label.setWordWrap(True)
        self.problems_label.setStyleSheet("background: #4a3a12; color: #ffe08a; padding: 6px; border-radius: 4px;")
        self.problems_label.hide()
        lay.addWidget(self.problems_label)

        # left column: 3-D view over the height map image; right column: report over the segment plot
        self.hsplit = QSplitter(Qt.Orientation.Horizontal)
        left = QSplitter(Qt.Orientation.Vertical)
        scene_col = QWidget()
        sl = QVBoxLayout(scene_col)
        sl.setContentsMargins(0, 0, 0, 0)
        sl.setSpacing(4)
        sbar = QHBoxLayout()
        self.colour_box = QComboBox()
        self.colour_box.addItems(["Height", "Coarseness S_best"])
        self.colour_box.setToolTip("Colour of the 3-D view: height, or the local coarseness (DTC window size S_best "
                                   "of each point, available once the scan is analysed)")
        self.zscale_box = QComboBox()
        self.zscale_box.addItems([z if z == "auto" else f"\u00d7{z}" for z in Z_SCALES])
        self.zscale_box.setToolTip("Height exaggeration of the 3-D view (auto: flat specimens get enough to see the relief)")
        for w in (QLabel("Colour"), self.colour_box, QLabel("Heights"), self.zscale_box):
            sbar.addWidget(w)
        sbar.addStretch(1)
        sl.addLayout(sbar)
        self.scene_box = QWidget()
        self.scene_layout = QVBoxLayout(self.scene_box)
        self.scene_layout.setContentsMargins(0, 0, 0, 0)
        self.scene_placeholder = QLabel("Loading\u2026")
        self.scene_placeholder.setObjectName("placeholderText")
        self.scene_placeholder.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.scene_layout.addWidget(self.scene_placeholder)
        sl.addWidget(self.scene_box, 1)
        left.addWidget(scene_col)
        mapbox = QWidget()
        ml = QVBoxLayout(mapbox)
        ml.setContentsMargins(0, 0, 0, 0)
        ml.setSpacing(2)
        self.map_caption = QLabel("Height map")
        self.map_caption.setObjectName("pageSubtitle")
        self.map_caption.setWordWrap(True)
        ml.addWidget(self.map_caption)
        self.map_view = ImageView(placeholder="No height map")
        self.map_view.setMinimumHeight(90)
        ml.addWidget(self.map_view, 1)
        left.addWidget(mapbox)
        left.setStretchFactor(0, 3)
        left.setStretchFactor(1, 2)
        self.hsplit.addWidget(left)

        right = QSplitter(Qt.Orientation.Vertical)
        rep_col = QWidget()
        rl = QVBoxLayout(rep_col)
        rl.setContentsMargins(0, 0, 0, 0)
        rl.setSpacing(4)
        rbar = QHBoxLayout()
        self.cutoff_spin = QDoubleSpinBox()
        self.cutoff_spin.setRange(0.08, 25.0)
        self.cutoff_spin.setDecimals(2)
        self.cutoff_spin.setSingleStep(0.1)
        self.cutoff_spin.setValue(0.8)
        self.cutoff_spin.setSuffix(" mm")
        self.cutoff_spin.setToolTip("Gaussian cut-off wavelength of the roughness datum (ISO 25178: 0.8 mm usual; "
                                    "grades need the grading file's cut-off)")
        self.reanalyse_button = QPushButton("Re-analyse")
        self.reanalyse_button.setToolTip("Analyse the height map again with this cut-off and save the report in the scan")
        for w in (QLabel("Cut-off"), self.cutoff_spin, self.reanalyse_button):
            rbar.addWidget(w)
        rbar.addStretch(1)
        rl.addLayout(rbar)
        self.report = ScanReport()
        scroll = QScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setFrameShape(QFrame.Shape.NoFrame)
        scroll.setWidget(self.report)          # never squeezed below its text: scrolls instead
        self.report_scroll = scroll
        scroll.verticalScrollBar().rangeChanged.connect(lambda *_: QTimer.singleShot(0, self._grow_report_if_scrolling))
        rl.addWidget(scroll, 1)
        right.addWidget(rep_col)
        self.plot = SegmentPlot()
        self.plot.setMinimumHeight(160)
        self.plot.legend.setWordWrap(True)      # its one-line legend would otherwise set the page's minimum width
        right.addWidget(self.plot)
        right.setStretchFactor(0, 1)
        right.setStretchFactor(1, 1)
        right.setCollapsible(0, False)
        right.setCollapsible(1, False)
        self.right_split = right
        self.hsplit.addWidget(right)
        self.hsplit.setStretchFactor(0, 11)
        self.hsplit.setStretchFactor(1, 9)
        lay.addWidget(self.hsplit, 1)
        self.legend = QLabel("")
        self.legend.setObjectName("pageSubtitle")
        self.legend.setWordWrap(True)
        lay.addWidget(self.legend)
        self.status = QLabel("")
        self.status.setObjectName("pageSubtitle")
        self.status.setWordWrap(True)
        lay.addWidget(self.status)

        self.colour_box.currentIndexChanged.connect(lambda *_: self._draw_scene(refit=False))
        self.zscale_box.currentIndexChanged.connect(lambda *_: self._draw_scene(refit=True))
        self.reanalyse_button.clicked.connect(lambda: self.reanalyse(self.cutoff_spin.value()))
        self.x3p_button.clicked.connect(lambda: self._ask_export(".x3p"))
        self.csv_button.clicked.connect(lambda: self._ask_export(".csv"))
        self._update_buttons()

    # ---------------------------------------------------------------- paths
    @property
    def catalog_path(self) -> Path:
        from core.io.catalog import CATALOG_FILENAME

        return Path(self.context.data_dir) / CATALOG_FILENAME

    @property
    def colour_mode(self) -> str:
        return "coarseness" if self.colour_box.currentIndex() == 1 else "height"

    def set_colour_mode(self, mode: str) -> None:
        self.colour_box.setCurrentIndex(1 if mode == "coarseness" else 0)

    # ---------------------------------------------------------------- loading
    def open(self, folder: str) -> None:
        """Show the scan session in ``folder`` (loaded in a worker)."""
        self.folder = str(folder)
        self._request += 1
        req = self._request
        self.title.setText(Path(folder).name)
        self.caption.setText(str(folder))
        self.status.setText("Reading the scan\u2026")
        self._busy = True
        self._update_buttons()
        t = run_task(self, load_scan_view, self.folder, self.catalog_path,
                     on_done=lambda d, req=req: self._on_loaded(req, d),
                     on_error=lambda exc, tb, req=req: self._on_failed(req, exc, tb),
                     on_progress=lambda f, text, req=req: self._on_progress(req, f, text))
        self._tasks = [x for x in self._tasks if x.running] + [t]

    def _on_progress(self, req: int, fraction: float, text: str) -> None:
        if req == self._request and text:
            self.status.setText(f"{text}\u2026")

    def _on_loaded(self, req: int, data: ScanViewData) -> None:
        if req != self._request:
            return
        self._busy = False
        self.set_data(data)
        self.loaded.emit(str(data.session.folder))

    def _on_failed(self, req: int, exc: BaseException, tb: str) -> None:
        if req != self._request:
            return
        log.info("scan view: %s", tb)
        self._busy = False
        self.data = None
        self.report.clear("The scan cannot be opened.")
        self.plot.clear()
        self.map_view.clear()
        self._clear_scene()
        self.problems_label.setText(f"Cannot open this scan: {exc}")
        self.problems_label.show()
        self.status.setText("")
        self._update_buttons()
        self.failed.emit(str(exc))

    # ---------------------------------------------------------------- display
    def set_data(self, data: ScanViewData) -> None:
        """Show prepared data (GUI thread)."""
        self.data = data
        s = data.session
        m = s.manifest
        self.title.setText(f"{s.folder.name}  \u2014  {s.summary}")
        bits = [f"source {s.source or 'unknown'}"]
        if s.created:
            bits.append(f"created {s.created.replace('T', ' ').split('+')[0]}")
        if s.frame:
            bits.append(f"{s.frame} frame")
        n = (m.get("counts") or {}).get("points")
        if n:
            bits.append(f"{n:,} points")
        if m.get("calibrations"):
            bits.append("calibrations: " + ", ".join(m["calibrations"]))
        self.caption.setText(" \u00b7 ".join(bits))
        self.caption.setToolTip(str(s.folder))
        msgs = ([s.problem_text()] if s.problems else []) + list(data.notes)
        self.problems_label.setText("\n".join(msgs))
        self.problems_label.setVisible(bool(msgs))
        self.report.set_report(s.report)
        if s.report and s.report.get("cutoff_mm"):
            self.cutoff_spin.setValue(float(s.report["cutoff_mm"]))
        self._fill_plot(s.report)
        self._show_map(data)
        self._draw_scene(refit=True)
        self.status.setText("")
        self._update_buttons()
        QTimer.singleShot(0, self._fit_report_height)

    def _fit_report_height(self) -> None:
        """Give the report the height its text needs at its width (the segment plot gets the rest)."""
        total = sum(self.right_split.sizes())
        if total < 200 or self.report.width() < 50:
            return
        h = self.report.heightForWidth(self.report.width())
        h = h if h > 0 else self.report.sizeHint().height()
        bar = self.right_split.widget(0).layout().itemAt(0).sizeHint().height()
        want = min(h + bar + 14, int(0.62 * total))
        self.right_split.setSizes([want, total - want])
        QTimer.singleShot(0, self._grow_report_if_scrolling)

    def _grow_report_if_scrolling(self) -> None:
        """Wrapped labels make the first estimate short: grow by what the scroll bar still hides."""
        extra = self.report_scroll.verticalScrollBar().maximum()
        if extra <= 0:
            return
        sizes = self.right_split.sizes()
        total = sum(sizes)
        want = min(sizes[0] + extra + 4, int(0.62 * total))
        if want > sizes[0]:
            self.right_split.setSizes([want, total - want])

    def resizeEvent(self, event) -> None:  # noqa: N802 - Qt API
        super().resizeEvent(event)
        if self.data is not None:
            QTimer.singleShot(0, self._fit_report_height)

    def _fill_plot(self, report: dict | None) -> None:
        self.plot.clear()
        if not report:
            return
        g = report.get("grading") or {}
        if g.get("labels"):
            self.plot.set_labels(list(g["labels"]))
        self.plot.set_thresholds(list(g.get("thresholds") or []) if g.get("applied") else [])
        nan = float("nan")
        for seg in report.get("segments") or []:
            sa = seg.get("Sa_um")
            dt = seg.get("dtc")
            self.plot.add_segment(float(seg["y0_mm"]), float(seg["y1_mm"]), nan if sa is None else float(sa),
                                  nan if dt is None else float(dt), seg.get("grade"))
        # from zero, so small differences between segments do not look like large ones
        sa = self.plot.values("sa")
        dt = np.concatenate([self.plot.values("dtc"),
                             [t for t in (g.get("thresholds") or []) if t is not None] if g.get("applied") else []])
        for p, v in ((self.plot.p_sa, sa), (self.plot.p_dtc, dt)):
            v = v[np.isfinite(v)] if len(v) else v
            if len(v):
                p.setYRange(0.0, float(v.max()) * 1.12 or 1.0, padding=0)

    def _show_map(self, data: ScanViewData) -> None:
        hm = data.session.heightmap
        if data.image_bgr is None or hm is None:
            self.map_view.clear()
            self.map_caption.setText("Height map: not available")
            return
        self.map_view.set_image(data.image_bgr)
        lo, hi = data.height_range_mm or (float("nan"), float("nan"))
        ny, nx = hm.shape
        rep = "" if data.session.repaired_mask is None else " \u00b7 red = repaired"
        self.map_caption.setText(
            f"Height map, weld left \u2192 right \u00b7 {ny} \u00d7 {nx} points, {hm.dy_mm:g} \u00d7 {hm.dx_mm:g} mm "
            f"\u00b7 colour {lo:.3f} \u2026 {hi:.3f} mm{rep} \u00b7 dark grey = not measured")

    def _ensure_scene(self):
        if self.scene is None:
            from widgets.scene3d import Scene3D

            self.scene = Scene3D()
            self.scene_layout.removeWidget(self.scene_placeholder)
            self.scene_placeholder.hide()
            self.scene_layout.addWidget(self.scene)
        return self.scene

    def _clear_scene(self) -> None:
        if self.scene is not None and not self.scene.closed:
            for n in ("scan", "scan_pending", "repaired"):
                self.scene.remove(n)
            bars = self.scene.plotter.scalar_bars
            for title in list(bars.keys()):
                try:
                    bars.remove_scalar_bar(title, render=False)
                except (KeyError, ValueError, AttributeError):
                    pass

    def _draw_scene(self, refit: bool = False) -> None:
        d = self.data
        if d is None:
            return
        has_c = d.coarseness is not None and np.isfinite(d.coarseness).any()
        self.colour_box.model().item(1).setEnabled(bool(has_c))
        if self.colour_mode == "coarseness" and not has_c:
            self.colour_box.blockSignals(True)
            self.colour_box.setCurrentIndex(0)
            self.colour_box.blockSignals(False)
        scene = self._ensure_scene()
        if scene.closed:
            return
        self._clear_scene()
        rep = d.repaired
        z_txt = self.zscale_box.currentText()
        self.z_scale = auto_z_scale(d.xyz) if z_txt == "auto" else float(z_txt.lstrip("\u00d7"))
        scene.plotter.set_scale(zscale=self.z_scale, reset_camera=False, render=False)
        if self.colour_mode == "coarseness":
            c = d.coarseness
            ok = ~rep & np.isfinite(c)
            lmax = ((d.report or {}).get("settings") or {}).get("dtc_lmax") or 5
            if ok.any():
                scene.set_points("scan", d.xyz[ok], scalars=c[ok], point_size=3, cmap="plasma", clim=(0, 4 * lmax),
                                 show_scalar_bar=True, scalar_bar_args=self._bar_args("S_best (px)"))
            pend = ~rep & ~np.isfinite(c)
            if pend.any():
                scene.set_points("scan_pending", d.xyz[pend], color=PENDING_COLOUR, point_size=2)
            self.legend.setText(f"Colour: local coarseness S_best (DTC window size, px) \u00b7 "
                                f"<span style='color:{PENDING_COLOUR}'>\u25cf</span> not evaluated (outside the bead crown "
                                f"or the cropped edges) \u00b7 <span style='color:{REPAIRED_COLOUR}'>\u25cf</span> repaired "
                                f"points \u00b7 heights \u00d7{self.z_scale:g}")
        else:
            ok = ~rep
            if ok.any():
                lo, hi = d.height_range_mm or (float(d.height.min()), float(d.height.max()))
                scene.set_points("scan", d.xyz[ok], scalars=d.height[ok], point_size=3, cmap="viridis",
                                 clim=(lo, hi if hi > lo else lo + 1e-6), show_scalar_bar=True,
                                 scalar_bar_args=self._bar_args("height (mm)"))
            known = d.session.repaired is not None or d.session.repaired_mask is not None
            rep_txt = (f"<span style='color:{REPAIRED_COLOUR}'>\u25cf</span> repaired points ({int(rep.sum()):,})"
                       if known else "no repair information stored")
            self.legend.setText(f"Colour: height (mm) \u00b7 {rep_txt} \u00b7 {len(d.xyz):,} of {d.n_points_total:,} "
                                f"points shown (from the {d.points_from}) \u00b7 heights \u00d7{self.z_scale:g}")
        if rep.any():
            scene.set_points("repaired", d.xyz[rep], color=REPAIRED_COLOUR, point_size=4)
        if refit and len(d.xyz):
            lo, hi = np.percentile(d.xyz, [0, 100], axis=0)
            c = 0.5 * (lo + hi) * np.array([1.0, 1.0, self.z_scale])
            span = float(max(hi[0] - lo[0], hi[1] - lo[1], 1e-3))
            scene.set_view(c + span * np.array([-0.9, -1.3, 1.1]), c)
            scene.reset_camera()
        scene.request_render()

    @staticmethod
    def _bar_args(title: str) -> dict:
        return {"title": title, "color": "#e6eaee", "vertical": True, "position_x": 0.86, "position_y": 0.1,
                "height": 0.7, "width": 0.06, "n_labels": 4, "fmt": "%.3g", "title_font_size": 12,
                "label_font_size": 11}

    # ---------------------------------------------------------------- actions
    def _update_buttons(self) -> None:
        hm_ok = self.data is not None and self.data.session.heightmap is not None
        for b in (self.reanalyse_button, self.x3p_button, self.csv_button):
            b.setEnabled(hm_ok and not self._busy)

    def reanalyse(self, cutoff_mm: float) -> None:
        """Analyse the scan again at ``cutoff_mm`` (worker) and save the report in the session."""
        if self.data is None or self.data.session.heightmap is None or self._busy:
            return
        self._request += 1
        req = self._request
        folder = str(self.data.session.folder)
        self._busy = True
        self._update_buttons()
        self.status.setText(f"Re-analysing with a {cutoff_mm:g} mm cut-off\u2026")
        t = run_task(self, reanalyse, folder, float(cutoff_mm), self.catalog_path,
                     on_done=lambda d, req=req: self._on_reanalysed(req, d),
                     on_error=lambda exc, tb, req=req: self._on_action_error(req, exc, tb))
        self._tasks = [x for x in self._tasks if x.running] + [t]

    def _on_reanalysed(self, req: int, data: ScanViewData) -> None:
        if req != self._request:
            return
        self._busy = False
        self.set_data(data)
        self.status.setText(data.notes[-1] if data.notes else "Re-analysed.")
        self.reanalysed.emit(str(data.session.folder))

    def _on_action_error(self, req: int, exc: BaseException, tb: str) -> None:
        log.info("scan view action: %s", tb)
        if req == self._request:
            self._busy = False
        self._update_buttons()
        self.status.setText(f"Error: {exc}")
        self.context.source_error.emit(str(exc))

    def _ask_export(self, suffix: str) -> None:
        if self.data is None:
            return
        kind = {".x3p": "X3P (ISO 25178-72) (*.x3p)", ".csv": "CSV height map (*.csv)"}[suffix]
        default = Path(self.data.session.folder) / f"{Path(self.data.session.folder).name}{suffix}"
        path, _ = QFileDialog.getSaveFileName(self, "Export the height map", str(default), kind)
        if path:
            if not path.lower().endswith(suffix):
                path += suffix
            self.export_to(path)

    def export_to(self, path: str) -> None:
        """Write the height map to ``path`` (.x3p / .csv / .npy) in a worker."""
        if self.data is None:
            return
        self.status.setText(f"Exporting {Path(path).name}\u2026")
        req = self._request
        t = run_task(self, export_heightmap, self.data.session, path,
                     on_done=lambda p: self._on_exported(str(p)),
                     on_error=lambda exc, tb, req=req: self._on_action_error(req, exc, tb))
        self._tasks = [x for x in self._tasks if x.running] + [t]

    def _on_exported(self, path: str) -> None:
        self.status.setText(f"Exported {path}")
        self.context.status_message.emit(f"Height map exported to {path}")
        self.exported.emit(path)

    def shutdown(self) -> None:
        if self.scene is not None:
            self.scene.close()
