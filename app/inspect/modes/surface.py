"""Inspect mode "surface": weld-surface roughness during a pass and in review.

What the technician sees (issue 8): the scan in a 3-D view coloured by local coarseness (the DTC
S_best of each pixel, once its segment is evaluated; grey before, and outside the evaluated bead
crown), repaired stripe points in their own colour (red, as in paper 001 Fig. 11), and a plot
along the weld of Sa and DTC per segment with the grade. A segment's figures appear as soon as
the segment is scanned (plus the datum's 0.6 mm of look-ahead).

Sources of profiles:
- "Simulated pass": a graded weld bead (smooth -> rough -> very rough, ``core.sim.specimens``)
  with stripe loss from ambient light and glints, scanned at ``SIM_SPEED_MM_S``; lost points are
  repaired by the chosen method before the roughness analysis;
- "Live source": the active source's frames as **measured** by the shared live laser pipeline
  (``app.live.laser_processor``; in the reader thread, every frame, also those the display
  drops): each frame's per-column profile ``meta["profile"]`` (sensor-frame x, z, intensity,
  stripe flags) is resampled onto a fixed x grid, one row per frame, placed along the weld by
  ``encoder_mm``. The grid is the one a grading table was calibrated for: rows are the profile
  pitch (travel per frame) apart, and x is resampled (point-sampled, downsampling only - the
  sensor's columns are finer) to the x spacing of the table calibrated for that pitch
  (``core.surface.grading.table_for_profiles``); the default cell (0.12 mm pitch) is graded by
  ``resources/grading_0.05x0.12mm.json``. A pitch without a table is analysed on a 0.05 mm x grid
  but not graded, and the status line says why and what to do. Lost columns (flag 8: no stripe centre, or a doubled line) are repaired by
  the chosen method - "model" is paper 001's, with the measured stripe intensity and the rig's
  geometry from the calibration - and drawn red; they never count as measured. Frames of another
  measuring pipeline that only carry ``meta["scan_points_mm"]`` are used too (without intensity:
  no model repair). The simulator's ground truth is never used here. The profile pitch along
  the weld must be fine enough for the cut-off (5 rows per cut-off), else the page says so and
  shows the scan only. When measured frames arrive and no pass was started, a live pass starts
  by itself;
- "Open height map...": a whole map file (.npy/.csv/.x3p), analysed segment by segment.

Heavy work (simulation, repair, segment figures) runs in a worker (``app.workers.run_task``), one
task at a time; the GUI thread only paints.
"""
from __future__ import annotations

import dataclasses
import threading
from collections import deque
from typing import Any

import numpy as np
from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import (QComboBox, QFileDialog, QHBoxLayout, QLabel, QPushButton, QSplitter, QVBoxLayout,
                               QWidget)

from app.registry import InspectMode
from widgets.scene3d import Scene3D
from widgets.segment_plot import SegmentPlot

SIM_SPEED_MM_S = 10.0
TICK_MS = 100
SCENE_UPDATE_MS = 250
REPAIRED_COLOUR = "#ff3030"
PENDING_COLOUR = "#8a949e"
DISPLAY_STRIDE = 2
LIVE_DX_MM = 0.05          #: x grid of live rows when no grading table fits the pass
MAX_FILL_ROWS = 200        #: at most this many missing rows (encoder jumps) are filled with NaN


def _grading():
    from core.errors import WeldscopeError
    from core.surface.grading_file import load_grading

    try:
        return load_grading()
    except WeldscopeError:
        return None


def _gradings() -> list:
    """All shipped grading tables (resources/grading_*.json), the default first."""
    from core.surface.grading_file import load_gradings

    return load_gradings()[0]


def table_for_map(tables: list, dx_mm: float, dy_mm: float, cutoff_mm: float = 0.8) -> tuple[Any, str]:
    """(table calibrated for a dx x dy map, "") or (None, "Not graded: why and what to do")."""
    from core.errors import CompatibilityError
    from core.surface.grading import select_table

    if not tables:
        return None, "Not graded: no grading file could be read (resources/grading_*.json)."
    try:
        return select_table(tables, dx_mm, dy_mm, cutoff_mm, source="this scan"), ""
    except CompatibilityError as exc:
        return None, f"Not graded: {exc}"


def native_spacing(x_mm: np.ndarray) -> float:
    """Median spacing of a profile's measured x positions (the sensor's own resolution across), mm."""
    x = np.sort(np.asarray(x_mm, float)[np.isfinite(x_mm)])
    d = np.diff(x)
    d = d[d > 1e-6]
    return float(np.median(d)) if d.size else float("inf")


class PassModel:
    """State of one pass: rows so far, their repair status, the coarseness map and segment figures.

    Pure numpy (testable without Qt). ``process(rows, intensity, usable)`` repairs and analyses a
    chunk of profiles and returns the newly completed segments.
    """

    def __init__(self, x_mm: np.ndarray, dy_mm: float, method: str = "model", grading=None,
                 segment_mm: float = 5.0, cutoff_mm: float = 0.8, geometry=None, grading_note: str = "") -> None:
        from core.laser.repair import RepairGeometry
        from core.surface.segments import SegmentAnalyzer

        self.x_mm = np.asarray(x_mm, float)
        self.dy = float(dy_mm)
        self.method = method
        self.grading = grading
        self.geometry = geometry or RepairGeometry()
        self.analyzer = SegmentAnalyzer(self.x_mm, dy_mm, segment_mm, cutoff_mm, "auto", grading=grading)
        #: why the segments get no grade ("" when graded): the caller's reason, else the analyser's
        self.grading_note = grading_note or (f"Not graded: {self.analyzer.grading_note}"
                                             if self.analyzer.grading_note else "")
        if grading is None and not self.grading_note:
            self.grading_note = "Not graded: no grading table."
        self.z_rows: list[np.ndarray] = []
        self.status_rows: list[np.ndarray] = []
        self.coarseness: list[np.ndarray] = []
        self.segments: list = []
        self.analyse = True          #: False: keep the scan for display only (e.g. too coarse a pitch)

    @property
    def n_rows(self) -> int:
        return len(self.z_rows)

    def process(self, z: np.ndarray, intensity: np.ndarray | None = None, usable: np.ndarray | None = None) -> list:
        from core.laser.repair import LOST, MEASURED, repair_profile, repair_profile_mmo

        z = np.atleast_2d(np.asarray(z, float))
        out_z = np.empty_like(z)
        out_s = np.empty(z.shape, np.int8)
        for i in range(z.shape[0]):
            if self.method == "model" and intensity is not None:
                r = repair_profile(self.x_mm, z[i], intensity[i], usable=None if usable is None else usable[i],
                                   geometry=self.geometry)
                out_z[i], out_s[i] = r.z_mm, r.status
            elif self.method == "mmo":
                r = repair_profile_mmo(self.x_mm, z[i])
                out_z[i], out_s[i] = r.z_mm, r.status
            else:
                out_z[i] = z[i]
                out_s[i] = np.where(np.isfinite(z[i]), MEASURED, LOST)
        self.z_rows.extend(out_z)
        self.status_rows.extend(out_s)
        self.coarseness.extend(np.full(z.shape, np.nan))
        if not self.analyse:
            return []
        new = self.analyzer.add_rows(out_z)
        self._place(new)
        return new

    def finish(self) -> list:
        if not self.analyse:
            return []
        new = self.analyzer.finish()
        self._place(new)
        return new

    def _place(self, segs: list) -> None:
        for f in segs:
            self.segments.append(f)
            if f.s_best is None:
                continue
            r0, r1 = f.rows
            c0, c1 = f.cols
            for k, r in enumerate(range(r0, r1)):
                self.coarseness[r][c0:c1] = f.s_best[k]

    def display_points(self, stride: int = DISPLAY_STRIDE) -> dict[str, np.ndarray]:
        """Points for the view: graded (xyz + S_best), pending (xyz) and repaired (xyz)."""
        from core.laser.repair import REPAIRED

        # ``process`` may be appending in a worker thread: use the rows all three lists have.
        n = min(len(self.z_rows), len(self.status_rows), len(self.coarseness))
        if not n:
            e = np.zeros((0, 3))
            return {"graded": e, "graded_s": np.zeros(0), "pending": e, "repaired": e}
        Z = np.array(self.z_rows[:n:stride])[:, ::stride]
        S = np.array(self.status_rows[:n:stride])[:, ::stride]
        C = np.array(self.coarseness[:n:stride])[:, ::stride]
        ys = (np.arange(0, n, stride) * self.dy)[:, None] * np.ones((1, Z.shape[1]))
        xs = np.ones((Z.shape[0], 1)) * self.x_mm[::stride][None, :]
        ok = np.isfinite(Z)
        rep = ok & (S == REPAIRED)
        graded = ok & ~rep & np.isfinite(C)
        pending = ok & ~rep & ~np.isfinite(C)

        def pts(m: np.ndarray) -> np.ndarray:
            return np.column_stack([xs[m], ys[m], Z[m]])

        return {"graded": pts(graded), "graded_s": C[graded], "pending": pts(pending), "repaired": pts(rep)}


def _simulate_pass(seed: int = 0):
    from core.sim.specimens import bead_scan

    return bead_scan(seed=seed)


class SurfacePage(QWidget):
    def __init__(self, context: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.context = context
        self.gradings = _gradings()
        self.grading = self.gradings[0] if self.gradings else None     # the default: labels, plot scale
        self.model: PassModel | None = None
        self.scan = None
        self._fed = 0
        self._busy = False
        self._pending: list[tuple] = []
        self._live = False
        self._live_grid: np.ndarray | None = None
        self._live_last_y: float | None = None
        self._dirty = False
        self._view_pending = True
        self._extent: tuple[np.ndarray, np.ndarray] | None = None
        self._seed = 0
        self._auto_live = True               # start a live pass by itself on the first measured frame
        self._live_collect = False           # the reader thread collects rows (set on the GUI thread)
        self._live_lock = threading.Lock()
        self._live_rows: deque = deque()
        self._live_stats = {"rows": 0, "lost": 0, "points": 0}
        self._live_geometry = None
        self._live_calibration = ""
        from app.live.laser_processor import laser_pipeline

        self.pipeline = laser_pipeline(context)

        lay = QVBoxLayout(self)
        bar = QHBoxLayout()
        self.source_box = QComboBox()
        self.source_box.addItems(["Simulated pass (graded bead)", "Live source"])
        self.method_box = QComboBox()
        self.method_box.addItems(["model", "mmo", "none"])
        self.method_box.setToolTip("How lost stripe points are repaired before the roughness analysis")
        self.start_button = QPushButton("\u25b6  Start pass")
        self.stop_button = QPushButton("\u25a0  Stop")
        self.open_button = QPushButton("Open height map\u2026")
        self.status = QLabel("Ready.")
        for w in (QLabel("Profiles:"), self.source_box, QLabel("Repair:"), self.method_box, self.start_button,
                  self.stop_button, self.open_button):
            bar.addWidget(w)
        bar.addStretch(1)
        lay.addLayout(bar)
        split = QSplitter(Qt.Orientation.Horizontal)
        self.scene = Scene3D()
        labels = self.grading.labels if self.grading is not None else ["smooth", "rough", "very rough"]
        self.plot = SegmentPlot(labels)
        if self.grading is not None:
            self.plot.set_thresholds(self.grading.primary.thresholds)
        split.addWidget(self.scene)
        split.addWidget(self.plot)
        split.setSizes([700, 500])
        lay.addWidget(split, 1)
        self.legend = QLabel(f'<span style="color:{REPAIRED_COLOUR}">&#9679;</span> repaired stripe points &nbsp; '
                             f'<span style="color:{PENDING_COLOUR}">&#9679;</span> not yet graded / outside the crown '
                             '&nbsp; colour: local coarseness S_best (px)')
        lay.addWidget(self.legend)
        lay.addWidget(self.status)

        self.timer = QTimer(self)
        self.timer.setInterval(TICK_MS)
        self.timer.timeout.connect(self._tick)
        self.scene_timer = QTimer(self)
        self.scene_timer.setInterval(SCENE_UPDATE_MS)
        self.scene_timer.timeout.connect(self._update_scene)
        self.scene_timer.start()
        self.start_button.clicked.connect(self.start_pass)
        self.stop_button.clicked.connect(self.stop_pass)
        self.open_button.clicked.connect(self._open_map_dialog)
        context.frame_arrived.connect(self.on_frame)
        if hasattr(context, "source_changed"):
            context.source_changed.connect(lambda _spec: self.end_live_pass("the source changed"))
        runner = getattr(context, "source_runner", None)
        self._fed_by_runner = runner is not None and hasattr(runner, "add_processor")
        if self._fed_by_runner:
            runner.add_processor(self._collect)      # every frame, in the reader thread
        self.live_timer = QTimer(self)
        self.live_timer.setInterval(TICK_MS)
        self.live_timer.timeout.connect(self._drain_live)
        self.live_timer.start()
        self.stop_button.setEnabled(False)

    # ---------------------------------------------------------------- pass control
    def start_pass(self) -> None:
        self._auto_live = False
        self.stop_pass()
        self._extent = None
        self._view_pending = True
        self.plot.clear()
        self._pending, self._fed = [], 0
        self.model = None
        self.scan = None
        self._dirty = True
        self.start_button.setEnabled(False)
        self.stop_button.setEnabled(True)
        if self.source_box.currentIndex() == 1:
            self._live = True
            self._live_grid = None
            self._live_last_y = None
            self._live_first = None
            self._live_stats = {"rows": 0, "lost": 0, "points": 0}
            with self._live_lock:
                self._live_rows.clear()
            self._live_collect = True
            self.status.setText("Waiting for measured frames from the live source\u2026 "
                                f"({self.pipeline.status_text()})")
            return
        from app.workers import run_task

        self.status.setText("Simulating a graded weld pass with stripe loss\u2026")
        self._seed += 1
        self._busy = True
        run_task(self, _simulate_pass, self._seed, on_done=self._on_simulated, on_error=self._on_error)

    def stop_pass(self) -> None:
        self.timer.stop()
        self._live = False
        self._live_collect = False
        self.start_button.setEnabled(True)
        self.stop_button.setEnabled(False)

    def _on_simulated(self, scan) -> None:
        from core.laser.repair import RepairGeometry

        self._busy = False
        if not self.stop_button.isEnabled():
            return
        self.scan = scan
        dy = float(np.median(np.diff(scan.y_mm)))
        table, note = table_for_map(self.gradings, float(np.median(np.diff(scan.x_mm))), dy)
        self.model = PassModel(scan.x_mm, dy, self.method_box.currentText(), table,
                               geometry=RepairGeometry(**dataclasses.asdict(scan.geometry)), grading_note=note)
        self._show_table(table)
        self.rows_per_tick = max(1, int(round(SIM_SPEED_MM_S * TICK_MS / 1000.0 / dy)))
        zt = scan.z_mm
        self._extent = (np.array([scan.x_mm[0], scan.y_mm[0], float(np.nanmin(zt))]),
                        np.array([scan.x_mm[-1], scan.y_mm[-1], float(np.nanmax(zt))]))
        self.status.setText(f"Scanning at {SIM_SPEED_MM_S:g} mm/s: {scan.z_mm.shape[0]} profiles, "
                            f"{100 * np.isnan(scan.z_mm).mean():.0f} % of the stripe lost")
        self.timer.start()

    def _tick(self) -> None:
        if self.scan is None or self.model is None:
            return
        n = self.scan.z_mm.shape[0]
        a, b = self._fed, min(self._fed + self.rows_per_tick, n)
        if a < b:
            self._queue(self.scan.z_mm[a:b], self.scan.intensity[a:b], ~self.scan.saturated[a:b])
            self._fed = b
        if b >= n:
            self.timer.stop()
            self._queue(None, None, None)   # finish marker

    # ---------------------------------------------------------------- processing
    def _queue(self, z, intensity, usable) -> None:
        self._pending.append((z, intensity, usable))
        self._kick()

    def _kick(self) -> None:
        if self._busy or not self._pending or self.model is None:
            return
        from app.workers import run_task

        chunk, self._pending = self._pending, []
        finish = any(c[0] is None for c in chunk)
        parts = [c for c in chunk if c[0] is not None]
        self._busy = True
        run_task(self, _process_chunks, self.model, parts, finish, on_done=self._on_processed, on_error=self._on_error)

    def _on_processed(self, new_segments: list) -> None:
        self._busy = False
        for f in new_segments:
            self.plot.add_segment(f.y0_mm, f.y1_mm, f.Sa_um, f.dtc, f.grade)
        if new_segments:
            f = new_segments[-1]
            note = self.model.grading_note if (self.model is not None and not f.grade) else ""
            self.status.setText(f"Segment {f.index + 1} ({f.y0_mm:.1f}-{f.y1_mm:.1f} mm): Sa {f.Sa_um:.1f} um, "
                                f"DTC {f.dtc:.0f}, grade {f.grade or 'not graded'}"
                                + (f"   |   {self.live_summary()}" if self._live else "")
                                + (f"\n{note}" if note else ""))
        elif self._live and self.model is not None and self.model.analyse:
            note = self.model.grading_note if self.model.segments else ""
            self.status.setText(self.live_summary() + (f"\n{note}" if note else ""))
        self._dirty = True
        if self.model is not None and self.scan is not None and self._fed >= self.scan.z_mm.shape[0] and not self._pending:
            n_seg = len(self.model.segments)
            if n_seg and not self.timer.isActive():
                self.stop_button.setEnabled(False)
                self.start_button.setEnabled(True)
        self._kick()

    def _on_error(self, exc: BaseException, tb: str = "") -> None:
        self._busy = False
        self.stop_pass()
        self.status.setText(f"Error: {exc}")

    # ---------------------------------------------------------------- live frames
    def _collect(self, frame: Any) -> None:
        """Per frame (reader thread, or GUI thread without a SourceRunner): the measured profile of
        the frame (the shared laser pipeline measures it once) becomes a pending row."""
        if not self._live_collect:
            return
        self.pipeline.process(frame)
        row = live_row(frame)
        if row is not None:
            with self._live_lock:
                self._live_rows.append(row)

    def on_frame(self, frame: Any) -> None:
        """GUI thread: collect (without a runner) and start a live pass by itself on measured frames."""
        if not self._fed_by_runner and self.isVisible():
            self.pipeline.process(frame)             # no reader thread: measured here (once per frame)
        meta = frame.meta or {}
        if (self._auto_live and not self._live and not self._busy and self.model is None and self.isVisible()
                and meta.get("profile") is not None):
            self._auto_live = False
            self.source_box.setCurrentIndex(1)
            self.start_pass()
        if not self._fed_by_runner:
            self._collect(frame)
            self._drain_live()

    def _drain_live(self) -> None:
        """GUI thread (timer): pending rows -> resampled, repaired and analysed rows (worker)."""
        if not self._live:
            return
        with self._live_lock:
            rows = list(self._live_rows)
            self._live_rows.clear()
        for y, x, z, inten, flags, cal in rows:
            self._add_live_row(y, x, z, inten, flags, cal)

    def _add_live_row(self, y: float, x: np.ndarray, z: np.ndarray, inten: np.ndarray | None, flags: np.ndarray,
                      calibration: str) -> None:
        from core.laser.live import FLAG_LOST

        meas = np.isfinite(z) & np.isfinite(x) & ((flags & FLAG_LOST) == 0)
        if np.count_nonzero(meas) < 10:
            return
        if self._live_last_y is not None and y < self._live_last_y - 1.0:
            self.end_live_pass("the encoder ran backwards (a new pass)")
            return
        if self._live_last_y is not None and y <= self._live_last_y:
            return
        if self.model is None:
            if self._live_last_y is None:
                self._live_last_y = y
                self._live_first = (x, z, inten, flags)
                return
            dy = y - self._live_last_y
            x0, z0 = self._live_first[0], self._live_first[1]
            f0 = self._live_first[3]
            m0 = np.isfinite(z0) & np.isfinite(x0) & ((f0 & FLAG_LOST) == 0)
            table, note = self._live_table(dy, native_spacing(x0[m0]))
            lo, hi = np.percentile(x0[m0], [1, 99])
            self._live_grid = np.arange(lo, hi, table.spacing_mm if table is not None else LIVE_DX_MM)
            self._live_calibration = calibration
            method = self.method_box.currentText()
            self.model = PassModel(self._live_grid, dy, method, table, geometry=self._repair_geometry(),
                                   grading_note=note)
            self._show_table(table)
            if 0.8 / dy < 5:
                self.model.analyse = False
                self.status.setText(f"Live profiles are {dy:.2f} mm apart along the weld; the 0.8 mm cut-off needs "
                                    f"at most 0.16 mm. Showing the scan only (slow down or raise the frame rate).")
            self._queue_live(*self._live_first)
        else:
            gap = int(round((y - self._live_last_y) / self.model.dy)) - 1
            for _ in range(min(max(gap, 0), MAX_FILL_ROWS)):      # frames missing along the weld: empty rows
                self._queue(np.full((1, self._live_grid.size), np.nan), None, None)
        self._live_last_y = y
        self._queue_live(x, z, inten, flags)

    def _live_table(self, pitch_mm: float, native_dx_mm: float) -> tuple[Any, str]:
        """The grading table for live rows ``pitch_mm`` apart from a sensor resolving ``native_dx_mm``."""
        from core.surface.grading import table_for_profiles

        if not self.gradings:
            return None, "Not graded: no grading file could be read (resources/grading_*.json)."
        return table_for_profiles(self.gradings, pitch_mm, native_dx_mm)

    def _show_table(self, table) -> None:
        """The plot's threshold lines are those of the table grading the pass (none: not graded)."""
        self.plot.set_thresholds(table.primary.thresholds if table is not None else [])

    def end_live_pass(self, why: str) -> None:
        """Finish the live pass (the last segments are evaluated) and stop collecting."""
        if not self._live:
            return
        self._live_collect = False
        self._live = False
        if self.model is not None:
            self._queue(None, None, None)           # finish marker
            self.status.setText(f"Live pass ended: {why}. {self.live_summary()}. Start pass for a new one.")
        else:
            self.status.setText(f"Live pass ended: {why}.")
        self.start_button.setEnabled(True)
        self.stop_button.setEnabled(False)

    def _queue_live(self, x, z, inten, flags) -> None:
        from core.laser.live import resample_profile

        zr, ir, usable, lost = resample_profile(x, z, inten if inten is not None else np.full(len(x), np.nan), flags,
                                                self._live_grid)
        st = self._live_stats
        st["rows"] += 1
        st["lost"] += int(lost.sum())
        st["points"] += int(lost.sum() + np.isfinite(zr).sum())
        if inten is None:
            self._queue(zr[None, :], None, None)
        else:
            self._queue(zr[None, :], ir[None, :], usable[None, :])

    def _repair_geometry(self):
        """The repair's rig geometry from the calibration that measured the live frames."""
        from core.laser.live import repair_geometry_for
        from core.laser.repair import RepairGeometry

        cal = self.pipeline.last_laser_calibration
        return repair_geometry_for(cal) if cal is not None else RepairGeometry()

    def live_summary(self) -> str:
        """"N profiles, lost L % of the stripe, R % of it repaired" for the status line."""
        from core.laser.repair import REPAIRED

        st = self._live_stats
        n_rep = int(sum(int(np.count_nonzero(r == REPAIRED)) for r in self.model.status_rows)) if self.model else 0
        lost = st["lost"]
        text = (f"Live: {st['rows']} measured profiles, {100.0 * lost / max(st['points'], 1):.1f} % of the stripe lost, "
                f"{n_rep} of {lost} lost points repaired ({self.model.method if self.model else '-'})")
        if self._live_calibration:
            text += f" - {self._live_calibration}"
        return text

    # ---------------------------------------------------------------- files
    def _open_map_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open height map", str(self.context.data_dir),
                                              "Height maps (*.npy *.csv *.x3p)")
        if path:
            self.open_map(path)

    def open_map(self, path: str, spacing_mm: float | None = None) -> None:
        """Analyse a height map file segment by segment (worker)."""
        from app.workers import run_task

        self.stop_pass()
        self.plot.clear()
        self.status.setText(f"Analysing {path}\u2026")
        self._busy = True
        run_task(self, _analyse_file, path, spacing_mm, self.gradings, on_done=self._on_file, on_error=self._on_error)

    def _on_file(self, model: "PassModel") -> None:
        self._busy = False
        self.model = model
        self.scan = None
        self._extent = None
        self._view_pending = True
        for f in model.segments:
            self.plot.add_segment(f.y0_mm, f.y1_mm, f.Sa_um, f.dtc, f.grade)
        self._show_table(model.grading)
        self.status.setText(f"{len(model.segments)} segments analysed."
                            + (f"\n{model.grading_note}" if model.grading_note else ""))
        self._dirty = True

    # ---------------------------------------------------------------- 3-D view
    def _update_scene(self) -> None:
        if not self._dirty or self.model is None or not self.isVisible() or self.scene.closed:
            return
        self._dirty = False
        d = self.model.display_points()
        first = not self.scene.names() or self._view_pending
        self._view_pending = False
        if len(d["graded"]):
            self.scene.set_points("graded", d["graded"], scalars=d["graded_s"], point_size=3, cmap="plasma",
                                  clim=(0, 4 * (self.grading.dtc_lmax if self.grading else 5)))
        else:
            self.scene.remove("graded")
        self.scene.set_points("pending", d["pending"], color=PENDING_COLOUR, point_size=2)
        self.scene.set_points("repaired", d["repaired"], color=REPAIRED_COLOUR, point_size=4)
        if first and self.scene.names():
            self._oblique_view()

    def _oblique_view(self) -> None:
        """Look at the whole pass (its known extent, else the points so far) obliquely from the start side."""
        ext = getattr(self, "_extent", None)
        if ext is None:
            d = self.model.display_points() if self.model else None
            if d is None:
                return
            allp = np.concatenate([d["graded"], d["pending"], d["repaired"]])
            if not len(allp):
                return
            ext = (allp.min(axis=0), allp.max(axis=0))
        lo, hi = ext
        c = 0.5 * (lo + hi)
        span = float(np.max(hi[:2] - lo[:2]))
        self.scene.set_view(c + span * np.array([-1.0, -1.5, 1.4]), c)

    def shutdown(self) -> None:
        self.timer.stop()
        self.scene_timer.stop()
        self.live_timer.stop()
        self._live = False
        self._live_collect = False
        runner = getattr(self.context, "source_runner", None)
        if self._fed_by_runner and runner is not None:
            runner.remove_processor(self._collect)

    def closeEvent(self, event) -> None:  # noqa: N802
        self.shutdown()
        super().closeEvent(event)


def live_row(frame: Any) -> tuple | None:
    """(y_mm, x_mm, z_mm, intensity or None, flags, calibration) of a frame's measured profile, or None.

    From ``meta["profile"]`` (the live laser pipeline: per column, sensor frame), else from
    ``meta["scan_points_mm"]`` of another measuring pipeline (x, z of the points, no intensity).
    y is ``encoder_mm``, else the median y of the scan points. Never the simulator's truth."""
    meta = frame.meta or {}
    prof = meta.get("profile")
    pts = meta.get("scan_points_mm")
    enc = meta.get("encoder_mm")
    y = float(enc) if isinstance(enc, (int, float)) else None
    if isinstance(prof, dict) and prof.get("x_mm") is not None and prof.get("z_mm") is not None:
        x = np.asarray(prof["x_mm"], float).reshape(-1)
        z = np.asarray(prof["z_mm"], float).reshape(-1)
        inten = prof.get("intensity")
        inten = np.asarray(inten, float).reshape(-1) if inten is not None else None
        flags = np.asarray(prof.get("flags", np.zeros(len(x))), np.int64).reshape(-1)
        cal = str(prof.get("calibration") or "")
        if y is None and pts is not None and len(pts):
            y = float(np.median(np.asarray(pts, float).reshape(-1, 3)[:, 1]))
        return None if y is None else (y, x, z, inten, flags, cal)
    if pts is None:
        return None
    pts = np.asarray(pts, float).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < 10:
        return None
    if y is None:
        y = float(np.median(pts[:, 1]))
    return y, pts[:, 0], pts[:, 2], None, np.zeros(len(pts), np.int64), ""


def _process_chunks(model: PassModel, parts: list, finish: bool) -> list:
    """Worker: repair + analyse the queued chunks in order (one task at a time per model)."""
    new = []
    for z, inten, usable in parts:
        new += model.process(z, inten, usable)
    if finish:
        new += model.finish()
    return new


def _analyse_file(path: str, spacing_mm: float | None, tables: list) -> PassModel:
    from core.io.heightmap_files import read_heightmap

    hm = read_heightmap(path, spacing_mm)
    table, note = table_for_map(tables, hm.dx_mm, hm.dy_mm)
    model = PassModel(hm.x_mm, hm.dy_mm, "none", table, grading_note=note)
    model.process(hm.z_mm)
    model.finish()
    return model


def _factory(context: Any) -> QWidget:
    return SurfacePage(context)


MODE = InspectMode(key="surface", title="Surface", order=30, factory=_factory,
                   description="Weld-surface roughness: coarseness-coloured scan, repaired stripe data, Sa and DTC "
                               "per segment with the grade.")
