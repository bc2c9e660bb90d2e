"""Inspect mode "live": the active source's image, a 3-D view of the scan so far, figures,
Record / Stop, and replay controls (pause, step, seek) when the source is a recording.

3-D content:
- the **measured** scan: ``Frame.meta["scan_points_mm"]`` (N x 3 mm, workpiece / travel frame),
  written by the live laser pipeline (``app.live.laser_processor``: stripe -> profile -> scan in
  the reader thread, with the calibration files or, on simulated laser scenes without them, the
  simulator nominal calibration) or by any other pipeline; coloured by height and labelled
  "measured" with the calibration that measured it;
- the simulator's ground truth (``truth.profile_work_mm``) **only** when "Show simulator truth"
  is ticked, drawn green, for comparison;
plus always the workpiece plane (z = 0, sized to the scan), the workpiece axes and, when
``Frame.meta["T_work_sensor"]`` is present, the sensor's current pose. Points are kept for one
pass: when the encoder runs backwards (a looping simulation or a rewound replay) the scan
restarts. The 3-D view is updated at most 5 times a second and only while visible.

Image overlays: the measured stripe (``meta["profile"]["v_px"]``, orange),
``Frame.meta["overlay_uv_px"]`` (N x 2, orange) when a pipeline provides it, and the simulator's
true stripe (``truth.stripe_v_px``, dashed green) when "Show simulator truth" is ticked.
"""
from __future__ import annotations

import threading
from typing import Any

import numpy as np
import pyvista as pv
from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import (QCheckBox, QFrame, QHBoxLayout, QLabel, QPushButton, QSlider, QSplitter, QStyle,
                               QVBoxLayout, QWidget)

from app.registry import InspectMode
from widgets.figures_panel import FiguresPanel
from widgets.image_view import ImageView, Points, Polyline, Text
from widgets.scene3d import Scene3D

MAX_SCAN_POINTS = 200_000
SCENE_UPDATE_MS = 200
TRUTH_COLOUR = "#00e676"
MEASURED_STRIPE_COLOUR = "#b3ff9100"     # orange, 70 % opaque: the image's line stays visible


class ScanBuffer:
    """Points of the current pass (mm), restarted when the encoder runs backwards.

    Thread-safe: ``feed(frame)`` runs in the source's reader thread for every frame (registered
    with ``SourceRunner.add_processor``), ``points()`` on the GUI thread."""

    def __init__(self, max_points: int = MAX_SCAN_POINTS) -> None:
        self._lock = threading.Lock()
        self.max_points = max_points
        self.chunks: list[np.ndarray] = []
        self.count = 0
        self.last_encoder: float | None = None
        self.kind = ""
        self.version = 0

    def clear(self) -> None:
        with self._lock:
            self._clear()

    def _clear(self) -> None:
        self.chunks, self.count, self.last_encoder = [], 0, None
        self.version += 1

    def feed(self, frame: Any) -> None:
        """Add a frame's measured points (see ``frame_points``) and follow its encoder."""
        enc = (frame.meta or {}).get("encoder_mm")
        enc = float(enc) if isinstance(enc, (int, float)) else None
        pts, kind = frame_points(frame)
        self.add(pts if pts is not None else np.zeros((0, 3)), enc, kind)

    def feed_truth(self, frame: Any) -> None:
        """Add a frame's simulator ground-truth profile (``truth.profile_work_mm``), for comparison."""
        meta = frame.meta or {}
        enc = meta.get("encoder_mm")
        enc = float(enc) if isinstance(enc, (int, float)) else None
        t = (meta.get("truth") or {}).get("profile_work_mm")
        self.add(np.asarray(t, float).reshape(-1, 3) if t is not None else np.zeros((0, 3)), enc, "simulator truth")

    def add(self, pts: np.ndarray, encoder_mm: float | None, kind: str) -> None:
        pts = np.asarray(pts, float).reshape(-1, 3)
        pts = pts[np.isfinite(pts).all(axis=1)]
        with self._lock:
            if encoder_mm is not None and self.last_encoder is not None and encoder_mm < self.last_encoder - 1e-6:
                self._clear()
            if encoder_mm is not None:
                self.last_encoder = encoder_mm
            if not len(pts):
                return
            self.kind = kind
            self.chunks.append(pts)
            self.count += len(pts)
            while self.count > self.max_points and len(self.chunks) > 1:
                self.count -= len(self.chunks.pop(0))
            self.version += 1

    def points(self) -> np.ndarray:
        with self._lock:
            chunks = list(self.chunks)
        return np.concatenate(chunks) if chunks else np.zeros((0, 3))


def frame_points(frame: Any) -> tuple[np.ndarray | None, str]:
    """(N x 3 mm measured points, kind) of a frame for the 3-D view, or (None, "").

    Only measured data: ``meta["scan_points_mm"]``; kind is "measured" plus the calibration
    that measured them when the laser pipeline says (``meta["laser"]["calibration"]``). The
    simulator's truth is never returned here (see ``ScanBuffer.feed_truth``)."""
    meta = frame.meta or {}
    if meta.get("scan_points_mm") is not None:
        cal = (meta.get("laser") or {}).get("calibration")
        return np.asarray(meta["scan_points_mm"], float).reshape(-1, 3), (f"measured, {cal}" if cal else "measured")
    return None, ""


def numeric_figures(meta: dict) -> dict[str, float]:
    """Numeric entries of ``meta["figures"]`` (a dict); non-numbers are skipped."""
    figs = meta.get("figures") if isinstance(meta, dict) else None
    out: dict[str, float] = {}
    if isinstance(figs, dict):
        for k, v in figs.items():
            if isinstance(v, bool):
                continue
            if isinstance(v, (int, float, np.integer, np.floating)):
                out[str(k)] = v.item() if isinstance(v, np.generic) else v
    return out


class LiveMode(QWidget):
    def __init__(self, context: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.context = context
        self.scan = ScanBuffer()
        self.truth = ScanBuffer(max_points=MAX_SCAN_POINTS // 4)
        self._shown_version = -1
        self._truth_shown_version = -1
        self._caption = ""
        from app.live.laser_processor import laser_pipeline

        self.pipeline = laser_pipeline(context)
        self._fit_bounds: np.ndarray | None = None
        self._sensor_T: np.ndarray | None = None
        self._last_frame: Any = None
        self._frames = 0
        self._replay_len = 0

        root = QVBoxLayout(self)
        root.setContentsMargins(0, 0, 0, 0)
        root.setSpacing(0)
        root.addWidget(self._build_bar())

        body = QSplitter(Qt.Orientation.Horizontal)
        body.setChildrenCollapsible(False)
        self.image_view = ImageView(placeholder="Waiting for frames\u2026")
        self.image_view.setObjectName("liveImage")
        self.image_view.clicked.connect(self._on_image_clicked)
        self.scene = Scene3D()
        self.scene.setObjectName("liveScene")
        self.scene.setMinimumWidth(300)
        self.figures = FiguresPanel(title="Figures")
        self.figures.setMinimumWidth(300)
        body.addWidget(self.image_view)
        body.addWidget(self.scene)
        body.addWidget(self.figures)
        body.setStretchFactor(0, 5)
        body.setStretchFactor(1, 4)
        body.setStretchFactor(2, 0)
        body.setSizes([640, 520, 310])
        root.addWidget(body, 1)
        self._init_scene()
        self._init_figures()

        context.frame_arrived.connect(self.on_frame)
        context.source_changed.connect(self._on_source_changed)
        runner = getattr(context, "source_runner", None)
        self._fed_by_runner = runner is not None and hasattr(runner, "add_processor")
        if self._fed_by_runner:
            runner.add_processor(self._feed)         # every frame, in the reader thread
        if runner is not None:
            runner.recording_changed.connect(self._on_recording_changed)
            runner.opened.connect(self._on_opened)
            runner.state_changed.connect(self._on_runner_state)
        self._scene_timer = QTimer(self)
        self._scene_timer.setInterval(SCENE_UPDATE_MS)
        self._scene_timer.timeout.connect(self.update_scene)
        self._stats_timer = QTimer(self)
        self._stats_timer.setInterval(500)
        self._stats_timer.timeout.connect(self._update_stats)
        self._scene_timer.start()
        self._stats_timer.start()
        self._update_buttons()

    # ---------------------------------------------------------------- layout
    def _build_bar(self) -> QWidget:
        bar = QFrame()
        bar.setObjectName("modeBar")
        lay = QHBoxLayout(bar)
        lay.setContentsMargins(10, 6, 10, 6)
        lay.setSpacing(8)
        self.record_button = QPushButton("\u25cf  Record")
        self.record_button.setObjectName("recordButton")
        self.record_button.setToolTip("Record the live frames to a new folder under the data folder's recordings/")
        self.stop_button = QPushButton("\u25a0  Stop")
        self.stop_button.setToolTip("Stop recording (the recording is closed and listed in Review)")
        self.record_button.clicked.connect(self.start_recording)
        self.stop_button.clicked.connect(self.stop_recording)
        self.rec_label = QLabel("")
        self.rec_label.setObjectName("pageSubtitle")
        lay.addWidget(self.record_button)
        lay.addWidget(self.stop_button)
        lay.addWidget(self.rec_label)
        lay.addSpacing(16)
        # replay controls
        self.replay_box = QWidget()
        rl = QHBoxLayout(self.replay_box)
        rl.setContentsMargins(0, 0, 0, 0)
        st = self.style()
        self._icon_pause = st.standardIcon(QStyle.StandardPixmap.SP_MediaPause)
        self._icon_play = st.standardIcon(QStyle.StandardPixmap.SP_MediaPlay)
        self.pause_button = QPushButton(self._icon_pause, " Pause")
        self.pause_button.setCheckable(True)
        self.pause_button.toggled.connect(self._on_pause)
        self.step_button = QPushButton(st.standardIcon(QStyle.StandardPixmap.SP_MediaSkipForward), " Step")
        self.step_button.setToolTip("Show the next frame (pauses the replay)")
        self.step_button.clicked.connect(self._on_step)
        self.seek_slider = QSlider(Qt.Orientation.Horizontal)
        self.seek_slider.setMinimumWidth(160)
        self.seek_slider.sliderReleased.connect(self._on_seek)
        self.pos_label = QLabel("")
        for w in (self.pause_button, self.step_button, self.seek_slider, self.pos_label):
            rl.addWidget(w)
        self.replay_box.hide()
        lay.addWidget(self.replay_box, 1)
        lay.addStretch(1)
        self.truth_box = QCheckBox("Show simulator truth")
        self.truth_box.setToolTip("Simulated sources: draw the simulator's true stripe over the image (dashed green) "
                                  "and its true profile in the 3-D view (green), for comparison with the measured scan")
        self.truth_box.setChecked(False)
        self.truth_box.toggled.connect(lambda _: self.on_frame_refresh())
        self.autofit_box = QCheckBox("Auto-fit 3-D")
        self.autofit_box.setChecked(True)
        self.clear_button = QPushButton("Clear scan")
        self.clear_button.clicked.connect(self.clear_scan)
        self.fit_button = QPushButton("Fit view")
        self.fit_button.clicked.connect(self.fit_view)
        for w in (self.truth_box, self.autofit_box, self.clear_button, self.fit_button):
            lay.addWidget(w)
        return bar

    def _init_scene(self) -> None:
        L = 20.0
        for name, d, c in (("axis_x", (L, 0, 0), "#e74c3c"), ("axis_y", (0, L, 0), "#2ecc71"),
                           ("axis_z", (0, 0, L), "#3498db")):
            self.scene.set_mesh(name, pv.Line((0, 0, 0), d), color=c, line_width=4)
        self._set_plane(np.array([[-40.0, -40.0, 0.0], [40.0, 40.0, 0.0]]))
        self.scene.set_view((140, -160, 120), (0, 0, 0), (0, 0, 1))
        self.scene.plotter.add_text("workpiece frame (mm)", position="upper_left", font_size=9,
                                    color="#c9d2da", name="caption")

    def _set_plane(self, bounds: np.ndarray) -> None:
        lo, hi = bounds
        margin = 10.0
        cx, cy = (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2
        sx, sy = max(hi[0] - lo[0], 1.0) + 2 * margin, max(hi[1] - lo[1], 1.0) + 2 * margin
        plane = pv.Plane(center=(cx, cy, 0.0), direction=(0, 0, 1), i_size=sx, j_size=sy, i_resolution=1, j_resolution=1)
        self.scene.set_mesh("plane", plane, color="#7f8c99", opacity=0.35, show_edges=True, edge_color="#aab4be")

    def _init_figures(self) -> None:
        f = self.figures
        f.set_figure("Frame", None, "", "Live")
        f.set_figure("Time", None, "s", "Live")
        f.set_figure("Source rate", None, "fps", "Live")
        f.set_figure("Latency", None, "ms", "Live", tooltip="Capture to display on this computer")
        f.set_figure("Dropped", None, "frames", "Live", tooltip="Frames not shown because the display was busy")
        f.set_figure("Encoder", None, "mm", "Position")
        f.set_figure("Scan points", None, "", "Position")

    # ---------------------------------------------------------------- frames
    def _feed(self, frame: Any) -> None:
        """Per frame, in the reader thread (or the GUI thread without a SourceRunner): the laser
        pipeline measures the frame (once, shared with the other modes), then its measured points
        and, for the "Show simulator truth" comparison, the truth profile are accumulated."""
        self.pipeline.process(frame)
        self.scan.feed(frame)
        self.truth.feed_truth(frame)

    def on_frame(self, frame: Any) -> None:
        """Slot of ``context.frame_arrived`` (GUI thread; cheap)."""
        self._last_frame = frame
        self._frames += 1
        meta = frame.meta or {}
        enc = meta.get("encoder_mm")
        enc = float(enc) if isinstance(enc, (int, float)) else None
        if not self._fed_by_runner:
            self._feed(frame)
        T = meta.get("T_work_sensor")
        if T is not None:
            try:
                self._sensor_T = np.asarray(T, float).reshape(4, 4)
            except ValueError:
                self._sensor_T = None
        if not self.isVisible():
            return
        self.image_view.set_image(self._display_image(frame))
        self.image_view.set_overlays(self._overlays(frame))
        f = self.figures
        f.set_figure("Frame", int(frame.index), "", "Live")
        f.set_figure("Time", float(frame.t_s), "s", "Live", precision=2)
        f.set_figure("Encoder", enc, "mm", "Position", precision=2)
        w, h = frame.size
        f.set_figure("Image", f"{w}x{h}", "px", "Live")
        for k, v in numeric_figures(meta).items():
            f.set_figure(k, v, "", "Pipeline")
        if self._replay_len:
            self._update_replay_position()

    @staticmethod
    def _display_image(frame: Any) -> np.ndarray:
        """The image to show: a stereo pair side by side (left | right), else the image."""
        r = getattr(frame, "right", None)
        if r is not None and r.shape == frame.image.shape and r.dtype == frame.image.dtype:
            return np.hstack([frame.image, r])
        return frame.image

    def _overlays(self, frame: Any) -> list:
        meta = frame.meta or {}
        out: list = []
        prof = meta.get("profile")
        if isinstance(prof, dict) and prof.get("v_px") is not None:
            vm = np.asarray(prof["v_px"], float).reshape(-1)
            ok = np.isfinite(vm)
            out.append(Points(np.column_stack([np.flatnonzero(ok).astype(float), vm[ok]]),
                              color=MEASURED_STRIPE_COLOUR, size=2))
        uv = meta.get("overlay_uv_px")
        if uv is not None:
            out.append(Points(np.asarray(uv, float).reshape(-1, 2), color=MEASURED_STRIPE_COLOUR, size=3))
        truth = meta.get("truth") or {}
        v = truth.get("stripe_v_px")
        if self.truth_box.isChecked() and v is not None:      # on top of the measured stripe
            v = np.asarray(v, float).reshape(-1)
            xy = np.column_stack([np.arange(len(v), dtype=float), v])
            out.append(Polyline(xy, color="#dd00e676", width=1.5, dashed=True))
        label = f"#{frame.index}   t = {frame.t_s:.2f} s"
        if isinstance(prof, dict):
            label += "   orange: measured stripe"
        if self.truth_box.isChecked() and v is not None:
            label += "   dashed green: simulator truth"
        out.append(Text(8, 8, label, "#ffffff", 11))
        return out

    def update_scene(self) -> None:
        """Push the scan buffer to the 3-D view (timer; only while visible)."""
        if not self.isVisible() or self.scene.closed:
            return
        if self._sensor_T is not None:
            self._show_sensor(self._sensor_T)
        show_truth = self.truth_box.isChecked()
        truth_version = self.truth.version if show_truth else -2
        caption = self.caption_text(None, self.truth.count if show_truth else 0)
        if caption != self._caption:
            self._caption = caption
            self.scene.plotter.add_text(caption, position="upper_left", font_size=9, color="#c9d2da", name="caption")
            self.scene.request_render()
        if self.scan.version == self._shown_version and truth_version == self._truth_shown_version:
            return
        self._shown_version = self.scan.version
        self._truth_shown_version = truth_version
        pts = self.scan.points()
        tru = self.truth.points() if show_truth else np.zeros((0, 3))
        if len(tru):
            # every 8th column, a little larger than the measured points: green dots on the measured line
            self.scene.set_points("truth", tru, color=TRUTH_COLOUR, point_size=5)
        else:
            self.scene.remove("truth")
        if len(pts):
            self.scene.set_points("scan", pts, scalars=pts[:, 2], point_size=3, cmap="plasma")
        else:
            self.scene.remove("scan")
        self.figures.set_figure("Scan points", len(pts), "", "Position")
        both = [a for a in (pts, tru) if len(a)]
        if not both:
            return
        allp = np.concatenate(both)
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        bounds = np.array([lo, hi])
        self._set_plane(bounds)
        if self.autofit_box.isChecked():
            if self._fit_bounds is None or np.abs(bounds - self._fit_bounds).max() > 25.0:
                self._fit_bounds = bounds
                self._oblique_view(lo, hi)

    def caption_text(self, n_measured: int | None = None, n_truth: int = 0) -> str:
        """The 3-D view's caption: "measured" and the calibration, or why nothing is measured."""
        n = self.scan.count if n_measured is None else n_measured
        if n:
            kind = self.scan.kind or "measured"
            head, _, cal = kind.partition(", ")
            text = f"scan: {head} ({n} points)" + (f"\ncalibration: {cal}" if cal else "")
        else:
            st = self.pipeline.status_text()
            text = st if st.startswith("not measured") else f"no measured scan yet\n{st}"
        if n_truth:
            text += f"\ngreen: simulator truth ({n_truth} points, for comparison)"
        return text

    def _oblique_view(self, lo: np.ndarray, hi: np.ndarray) -> None:
        c = (lo + hi) / 2
        span = float(max(np.max(hi - lo), 40.0))
        self.scene.set_view((c[0] + 1.1 * span, c[1] - 1.3 * span, c[2] + 0.9 * span), tuple(c), (0, 0, 1))

    def _show_sensor(self, T: np.ndarray) -> None:
        if "sensor" not in self.scene.names():
            box = pv.Box(bounds=(-15, 15, -8, 8, 60, 90))
            self.scene.set_mesh("sensor", box, color="#3fa9f5", opacity=0.8)
        actor = self.scene.plotter.renderer.actors.get("sensor")
        if actor is not None:
            actor.user_matrix = T
            self.scene.request_render()

    def clear_scan(self) -> None:
        self.scan.clear()
        self.truth.clear()
        self._fit_bounds = None
        self.update_scene()

    def fit_view(self) -> None:
        pts = self.scan.points()
        if len(pts):
            self._oblique_view(pts.min(axis=0), pts.max(axis=0))
        else:
            self.scene.reset_camera()

    def _on_image_clicked(self, u: float, v: float) -> None:
        img = self._last_frame.image if self._last_frame is not None else None
        if img is None:
            return
        ui, vi = int(round(u)), int(round(v))
        if 0 <= vi < img.shape[0] and 0 <= ui < img.shape[1]:
            val = img[vi, ui]
            self.context.status_message.emit(f"Pixel u={u:.1f} v={v:.1f}: {np.asarray(val).tolist()}")

    # ---------------------------------------------------------------- figures from the runner
    def _update_stats(self) -> None:
        runner = getattr(self.context, "source_runner", None)
        if runner is None or not self.isVisible():
            return
        fps = runner.fps
        self.figures.set_figure("Source rate", fps if fps > 0 else None, "fps", "Live", precision=1)
        lat = runner.latency_s
        self.figures.set_figure("Latency", lat * 1000 if lat is not None else None, "ms", "Live", precision=1)
        self.figures.set_figure("Dropped", runner.frames_dropped, "frames", "Live")
        if runner.recording:
            self.rec_label.setText(f"\u25cf REC  {runner.recorded_frames} frames")
        self._update_buttons()

    # ---------------------------------------------------------------- recording
    def start_recording(self) -> None:
        runner = getattr(self.context, "source_runner", None)
        if runner is None:
            return
        from core.errors import WeldscopeError

        try:
            folder = runner.start_recording()
        except WeldscopeError as exc:
            self.context.source_error.emit(str(exc))
            return
        self.rec_label.setText(f"\u25cf REC  starting \u2026 {folder.name}")
        self.record_button.setEnabled(False)
        self.stop_button.setEnabled(True)

    def stop_recording(self) -> None:
        runner = getattr(self.context, "source_runner", None)
        if runner is not None:
            runner.stop_recording()
        self.stop_button.setEnabled(False)

    def _on_recording_changed(self, on: bool, folder: str) -> None:
        if not on:
            self.rec_label.setText(f"Saved: {folder}" if folder else "")
        self._update_buttons()

    def _update_buttons(self) -> None:
        runner = getattr(self.context, "source_runner", None)
        rec = bool(runner is not None and runner.recording)
        can = bool(runner is not None and runner.state in ("opening", "running"))
        self.record_button.setEnabled(can and not rec)
        self.stop_button.setEnabled(rec)

    # ---------------------------------------------------------------- replay
    def _replay(self) -> Any:
        runner = getattr(self.context, "source_runner", None)
        src = runner.source if runner is not None else None
        return src if src is not None and all(hasattr(src, a) for a in ("pause", "resume", "step", "seek")) else None

    def _on_source_changed(self, spec: str) -> None:
        self.scan.clear()
        self.truth.clear()
        self._fit_bounds = None
        self._sensor_T = None
        self.image_view.clear()
        self.pause_button.setChecked(False)
        self._replay_len = 0
        self.replay_box.hide()

    def _on_opened(self, name: str, fps: float) -> None:
        src = self._replay()
        if src is not None:
            self._replay_len = len(src)
            self.seek_slider.setRange(0, max(0, self._replay_len - 1))
            self.replay_box.show()
            self._update_replay_position()
        else:
            self._replay_len = 0
            self.replay_box.hide()

    def _on_runner_state(self, state: str) -> None:
        if state == "ended" and self._replay() is not None and not self.pause_button.isChecked():
            self.pause_button.setChecked(True)      # held on the last frame
        self._update_buttons()

    def _update_replay_position(self) -> None:
        src = self._replay()
        if src is None:
            return
        pos = int(getattr(src, "position", 0))
        if not self.seek_slider.isSliderDown():
            self.seek_slider.blockSignals(True)
            self.seek_slider.setValue(max(0, pos - 1))
            self.seek_slider.blockSignals(False)
        self.pos_label.setText(f"{max(0, pos)} / {self._replay_len}")

    def _on_pause(self, paused: bool) -> None:
        src = self._replay()
        if src is None:
            return
        (src.pause if paused else src.resume)()
        self.pause_button.setText(" Resume" if paused else " Pause")
        self.pause_button.setIcon(self._icon_play if paused else self._icon_pause)

    def _on_step(self) -> None:
        src = self._replay()
        if src is None:
            return
        if not self.pause_button.isChecked():
            self.pause_button.setChecked(True)
        src.step()

    def _on_seek(self) -> None:
        src = self._replay()
        if src is not None:
            self.scan.clear()
            self.truth.clear()
            src.seek(self.seek_slider.value())
            if self.pause_button.isChecked():
                src.step()

    # ---------------------------------------------------------------- lifecycle
    def showEvent(self, event) -> None:  # noqa: N802
        super().showEvent(event)
        if self._last_frame is not None:
            self.on_frame_refresh()

    def on_frame_refresh(self) -> None:
        """Show the last frame again (after the mode was hidden)."""
        f = self._last_frame
        if f is not None:
            self.image_view.set_image(self._display_image(f))
            self.image_view.set_overlays(self._overlays(f))
        self._shown_version = -1
        self._truth_shown_version = -1

    def closeEvent(self, event) -> None:  # noqa: N802
        runner = getattr(self.context, "source_runner", None)
        if self._fed_by_runner and runner is not None:
            runner.remove_processor(self._feed)
        self._scene_timer.stop()
        self._stats_timer.stop()
        self.scene.close()
        super().closeEvent(event)


def _factory(context: Any) -> QWidget:
    return LiveMode(context)


MODE = InspectMode(key="live", title="Live", order=0, factory=_factory,
                   description="Live image, 3-D scan so far and figures of the active source; Record / Stop.")
