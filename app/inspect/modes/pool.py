"""Inspect mode "pool": the weld-pool surface reconstructed from the synchronised stereo pair.

What the technician sees (issue 9):
- the pair side by side (left | right) with the matched features: RANSAC inliers as green
  lines, rejected mismatches as red lines, the guided (densified) points as cyan dots, and the
  pool edge found by the pre-processing in yellow;
- the reconstructed surface in a 3-D view coloured by depth below the plate (measured part
  opaque, the symmetric completion translucent), the triangulated points, and the pool centre
  (the lowest point) as a red ball raised above the surface on a stem down to the centre, with
  a label (x, y, depth); the view is fitted to the surface for the view's aspect;
- depth, width and length (and the matching figures and stage times) in the figures panel (the
  whole right column, no scrolling), and their history over the weld in two plots under the pair.

Frames come from the active source (``context.frame_arrived``; only stereo frames are used).
When the active source delivers single images (e.g. the default simulated cell), a banner says
so and offers a one-click switch to the simulated pool. "Run simulated pool" switches the source
to the simulator's pool scene; "Open pair..." loads two image files. Each pair is reconstructed in a worker (``app.workers.run_task``), one at a time;
while one runs, only the newest arriving pair is kept (older ones are dropped).

Calibration: the current "preset_stereo" calibration (Calibrate > Stereo). When none is set and
the frames come from the simulator, the simulator's ideal dot-target calibration is used and the
page says so. Errors (no texture, a calibration of another rig, images of different sizes) are
shown in the status line; the last surface is then cleared rather than left standing.
"""
from __future__ import annotations

import collections
from pathlib import Path
from typing import Any

import numpy as np
import pyvista as pv
from PySide6.QtCore import Qt
from PySide6.QtWidgets import (QCheckBox, QFileDialog, QFrame, QHBoxLayout, QLabel, QPushButton, QSizePolicy,
                               QSplitter, QVBoxLayout, QWidget)

from app.registry import InspectMode
from widgets.figures_panel import FiguresPanel
from widgets.image_view import ImageView, Points, Polyline, Text
from widgets.scene3d import Scene3D

INLIER_COLOUR = "#33e07a"
REJECTED_COLOUR = "#ff3b3b"
GUIDED_COLOUR = "#35d0ff"
EDGE_COLOUR = "#ffd23f"
HISTORY = 4000
#: vertical exaggeration of the 3-D view (a 1.5 mm deep pool over 15 mm looks flat at 1:1)
Z_EXAGGERATION = 3.0
#: pool-centre marker: radius and height above the highest shown surface point (shown mm)
CENTRE_RADIUS = 0.45
CENTRE_LIFT = 1.6
#: where the fitted surface goes in the 3-D view (normalised -1..1 across, -1..1 up): the bottom
#: is left to the colour bar, the top to the caption
FIT_BOX = ((-0.92, 0.92), (-0.66, 0.86))
PLACEHOLDER = "Waiting for a stereo pair \u2026  (Run simulated pool, or Open pair)"
MONO_TEXT = ("The active source ({src}) gives single images; the weld pool is reconstructed from a "
             "synchronised stereo pair.")


class _Engine:
    """Reconstructors by calibration (built in the worker, reused across pairs)."""

    def __init__(self) -> None:
        self._cache: dict[tuple, Any] = {}

    def reconstructor(self, cal_path: str | None, frame_meta: dict, size: tuple[int, int]):
        from core.errors import CalibrationError
        from core.stereo.pipeline import PoolReconstructor
        from core.stereo.triangulate import triangulator_for

        if cal_path:
            p = Path(cal_path)
            key = ("file", str(p), p.stat().st_mtime if p.exists() else 0.0)
            label = f"{p.name}"
        elif (frame_meta or {}).get("scene") == "pool":
            key = ("sim", str(frame_meta.get("rig", "")))
            label = "simulator's ideal dot-target calibration (no preset stereo calibration set)"
        else:
            raise CalibrationError("No preset stereo calibration is set: run Calibrate > Stereo (dot matrix) first, "
                                   "or use 'Run simulated pool'.")
        if key not in self._cache:
            if key[0] == "file":
                from app.commands.stereo_triangulate import load_stereo_calibration

                cal = load_stereo_calibration(cal_path)
            else:
                from core.sim.weld_pool import ideal_preset_calibration

                cal = ideal_preset_calibration()
            for old in self._cache.values():
                old[0].close()
            self._cache = {key: (PoolReconstructor(triangulator_for(cal, label)), label)}
        return self._cache[key]

    def close(self) -> None:
        for rec, _ in self._cache.values():
            rec.close()
        self._cache.clear()


def _reconstruct(engine: _Engine, cal_path: str | None, meta: dict, left: np.ndarray, right: np.ndarray,
                 names: tuple[str, str]) -> tuple[Any, str]:
    rec, label = engine.reconstructor(cal_path, meta, (left.shape[1], left.shape[0]))
    return rec.reconstruct(left, right, names=names), label


class PoolMode(QWidget):
    def __init__(self, context: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.context = context
        self.engine = _Engine()
        self._busy = False
        self._pending: tuple | None = None
        self._task: Any = None
        self.result: Any = None
        self.last_error = ""
        self.processed = 0
        self.dropped = 0
        self.history: collections.deque = collections.deque(maxlen=HISTORY)
        self._view_set = False

        root = QVBoxLayout(self)
        root.setContentsMargins(0, 0, 0, 0)
        root.setSpacing(0)
        root.addWidget(self._build_bar())
        # warnings of the last result (calibration, plate, implausible pool): loud, never silent
        self.warn_box = QLabel("")
        self.warn_box.setObjectName("poolWarnings")
        self.warn_box.setWordWrap(True)
        self.warn_box.setTextFormat(Qt.TextFormat.RichText)
        self.warn_box.setStyleSheet("#poolWarnings { background: #4a2a12; color: #ffd9a8; border: 1px solid #d9822b;"
                                    " border-radius: 4px; padding: 4px 8px; margin: 2px 6px; }")
        self.warn_box.hide()
        root.addWidget(self.warn_box)
        body = QSplitter(Qt.Orientation.Horizontal)
        body.setChildrenCollapsible(False)
        # left column: the source banner, the pair and, under it, the history plots
        left_col = QWidget()
        ll = QVBoxLayout(left_col)
        ll.setContentsMargins(0, 0, 0, 0)
        ll.setSpacing(4)
        ll.addWidget(self._build_banner())
        self.image_view = ImageView(placeholder=PLACEHOLDER)
        self.image_view.setObjectName("poolImage")
        ll.addWidget(self.image_view, 3)
        hist = QWidget()
        hl = QHBoxLayout(hist)
        hl.setContentsMargins(0, 0, 0, 0)
        self._build_history(hl)
        ll.addWidget(hist, 2)
        self.scene = Scene3D()
        self.scene.setObjectName("poolScene")
        self.scene.setMinimumWidth(320)
        self.figures = FiguresPanel(title="Weld pool")
        self.figures.setMinimumWidth(250)
        body.addWidget(left_col)
        body.addWidget(self.scene)
        body.addWidget(self.figures)
        body.setStretchFactor(0, 5)
        body.setStretchFactor(1, 4)
        body.setStretchFactor(2, 0)
        body.setSizes([640, 560, 270])
        root.addWidget(body, 1)
        self._init_figures()
        self.scene.plotter.add_text(f"pool surface, world frame (mm), height x{Z_EXAGGERATION:g}",
                                    position="upper_left", font_size=9, color="#c9d2da", name="caption")
        context.frame_arrived.connect(self.on_frame)
        context.source_changed.connect(self._on_source_changed)

    # ---------------------------------------------------------------- layout
    def _build_bar(self) -> QWidget:
        bar = QFrame()
        bar.setObjectName("modeBar")
        lay = QHBoxLayout(bar)
        lay.setContentsMargins(10, 6, 10, 6)
        self.sim_button = QPushButton("Run simulated pool")
        self.sim_button.setToolTip("Switch the source to the simulated GMAW pool seen by the stereo rig")
        self.sim_button.clicked.connect(self.run_simulation)
        self.open_button = QPushButton("Open pair\u2026")
        self.open_button.setToolTip("Reconstruct a left/right image pair from files")
        self.open_button.clicked.connect(self.open_pair)
        self.points_box = QCheckBox("Show points")
        self.points_box.setChecked(True)
        self.points_box.toggled.connect(lambda _: self._show_result(self.result) if self.result else None)
        self.clear_button = QPushButton("Clear history")
        self.clear_button.clicked.connect(self.clear_history)
        self.status = QLabel("")
        self.status.setObjectName("pageSubtitle")
        self.status.setWordWrap(True)
        for w in (self.sim_button, self.open_button, self.points_box, self.clear_button):
            lay.addWidget(w)
        lay.addWidget(self.status, 1)
        return bar

    def _build_banner(self) -> QWidget:
        """Shown while the active source gives single images: says so, with a one-click switch."""
        self.banner = QFrame()
        self.banner.setObjectName("poolSourceBanner")
        self.banner.setStyleSheet("#poolSourceBanner { background: #3a3320; border: 1px solid #a8892c; border-radius: 4px; }")
        lay = QHBoxLayout(self.banner)
        lay.setContentsMargins(10, 6, 10, 6)
        self.banner_text = QLabel("")
        self.banner_text.setObjectName("poolSourceBannerText")
        self.banner_text.setStyleSheet("background: transparent; color: #f3e3b0;")
        self.banner_text.setWordWrap(True)
        self.banner_text.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Preferred)
        self.banner_button = QPushButton("Switch to the simulated weld pool")
        self.banner_button.setToolTip("Set the source to the simulator's GMAW pool seen by the stereo rig (sim:pool)")
        self.banner_button.clicked.connect(self.run_simulation)
        lay.addWidget(self.banner_text, 1)
        lay.addWidget(self.banner_button)
        self.banner.hide()
        return self.banner

    def _build_history(self, layout) -> None:
        import pyqtgraph as pg

        self.size_plot = pg.PlotWidget(background="#1b2026")
        self.size_plot.setLabel("left", "mm")
        # the title names the curves in their colours (a legend would sit on the curves)
        self.size_plot.setTitle('<span style="color:#35d0ff">width</span> / <span style="color:#ffd23f">length</span>'
                                ' over the weld', color="#c9d2da", size="9pt")
        self.width_curve = self.size_plot.plot([], [], pen=pg.mkPen("#35d0ff", width=2), name="width")
        self.length_curve = self.size_plot.plot([], [], pen=pg.mkPen("#ffd23f", width=2), name="length")
        self.depth_plot = pg.PlotWidget(background="#1b2026")
        self.depth_plot.setLabel("left", "mm")
        self.depth_plot.setTitle("depth over the weld", color="#c9d2da", size="9pt")
        self.depth_curve = self.depth_plot.plot([], [], pen=pg.mkPen("#ff7f50", width=2), symbol="o", symbolSize=4)
        for p in (self.size_plot, self.depth_plot):
            # time with its unit: pyqtgraph scales it with an SI prefix ("t (ms)") instead of
            # appending a bare multiplier to a label that already has a unit ("t (s) (x0.001)")
            p.setLabel("bottom", "t", units="s")
            p.setMinimumHeight(150)
            layout.addWidget(p, 1)

    def _init_figures(self) -> None:
        f = self.figures
        for name, unit in (("Depth", "mm"), ("Width", "mm"), ("Length", "mm"), ("Centre x", "mm"), ("Centre y", "mm")):
            f.set_figure(name, None, unit, "Pool")
        for name, unit in (("Matches", ""), ("Inliers", ""), ("Inlier rate", "%"), ("Points", ""),
                           ("Features L/R", "")):
            f.set_figure(name, None, unit, "Matching")
        for name in ("Pair", "Detect", "Describe", "RANSAC", "Guided", "Surface"):
            f.set_figure(name, None, "ms", "Time", tooltip="wall time (grows with the machine's load; "
                                                           "bench pool gives wall and CPU time)")
        f.set_figure("Frames", 0, "", "Stream")
        f.set_figure("Dropped", 0, "", "Stream", tooltip="Pairs skipped because the previous one was still running")

    # ---------------------------------------------------------------- input
    def run_simulation(self) -> None:
        self.context.request_source("sim:pool")
        self.banner.hide()
        self.status.setText("Simulated pool: rendering the first pair \u2026")

    def _on_source_changed(self, spec: str) -> None:
        self._mono = False
        self.banner.hide()
        self.image_view.placeholder = PLACEHOLDER
        self.image_view.update()

    def _show_mono_banner(self) -> None:
        src = getattr(self.context, "source_spec", "") or "?"
        names = {"sim": "the simulated cell", "sim:cell": "the simulated cell"}
        self.banner_text.setText(MONO_TEXT.format(src=names.get(src, src)))
        self.banner.show()
        if self.result is None:
            self.image_view.placeholder = "No stereo pair: the active source gives single images."
            self.image_view.update()

    def open_pair(self) -> None:
        left, _ = QFileDialog.getOpenFileName(self, "Left image", "", "Images (*.png *.jpg *.jpeg *.tif *.tiff *.bmp)")
        if not left:
            return
        right, _ = QFileDialog.getOpenFileName(self, "Right image", str(Path(left).parent),
                                               "Images (*.png *.jpg *.jpeg *.tif *.tiff *.bmp)")
        if right:
            self.process_files(left, right)

    def process_files(self, left: str, right: str) -> None:
        from app.commands.pool import read_image
        from core.errors import WeldscopeError

        try:
            L, R = read_image(left, "left image"), read_image(right, "right image")
        except WeldscopeError as exc:
            self._on_error(exc, "")
            return
        self._submit(L, R, {"source": "files"}, 0.0, (f"left image {Path(left).name}", f"right image {Path(right).name}"))

    def on_frame(self, frame: Any) -> None:
        """Slot of ``context.frame_arrived``: stereo frames are reconstructed (newest wins)."""
        if getattr(frame, "right", None) is None:
            if not getattr(self, "_mono", False):
                self._mono = True
                self._show_mono_banner()
            return
        if getattr(self, "_mono", False) or self.banner.isVisible():
            self._mono = False
            self.banner.hide()
        self._submit(frame.image, frame.right, dict(frame.meta or {}), float(frame.t_s), ("left image", "right image"))

    def _submit(self, left: np.ndarray, right: np.ndarray, meta: dict, t_s: float, names: tuple[str, str]) -> None:
        job = (left, right, meta, t_s, names)
        if self._busy:
            if self._pending is not None:
                self.dropped += 1
            self._pending = job
            return
        self._start(job)

    def _start(self, job: tuple) -> None:
        from app.workers import run_task

        left, right, meta, t_s, names = job
        self._busy = True
        self._job = job
        cal = self.context.calibration_path("preset_stereo")
        self._task = run_task(self, _reconstruct, self.engine, str(cal) if cal else None, meta, left, right, names,
                              on_done=self._on_done, on_error=self._on_error)

    def _next(self) -> None:
        self._busy = False
        self._task = None
        if self._pending is not None:
            job, self._pending = self._pending, None
            self._start(job)

    # ---------------------------------------------------------------- results
    def _on_done(self, payload: Any) -> None:
        res, label = payload
        self.result = res
        self.last_error = ""
        self.processed += 1
        left, right, meta, t_s, _ = self._job
        self.history.append((t_s, res.width_mm, res.length_mm, res.depth_mm))
        self._pair = (left, right)
        self.status.setText(f"Calibration: {label}")
        self._show_warnings(res.messages)
        if self.isVisible():
            self._show_result(res)
        self._next()

    def _show_warnings(self, messages: list) -> None:
        import html

        if not messages:
            self.warn_box.hide()
            self.warn_box.setText("")
            return
        self.warn_box.setText("<b>\u26a0 Warning" + ("s" if len(messages) > 1 else "") + ":</b><br>"
                              + "<br>".join(f"\u2022 {html.escape(str(m))}" for m in messages))
        self.warn_box.show()

    def _on_error(self, exc: BaseException, tb: str) -> None:
        from core.errors import WeldscopeError

        msg = str(exc) if isinstance(exc, WeldscopeError) else f"Reconstruction failed: {exc!r}"
        self.last_error = msg
        self.result = None
        self.status.setText(msg)
        self._show_warnings([])
        self.context.status_message.emit(msg)
        # no stale surface: clear the 3-D view and the pool figures
        for name in ("surface", "completed", "points", "centre", "centre_stem", "centre_label-labels"):
            self.scene.remove(name)
        for name in ("Depth", "Width", "Length", "Centre x", "Centre y"):
            self.figures.set_figure(name, None, "mm", "Pool")
        if getattr(self, "_job", None) is not None and self._job[0] is not None and self.isVisible():
            left, right = self._job[0], self._job[1]
            if left.shape == right.shape:
                self.image_view.set_image(np.hstack([left, right]))
            self.image_view.set_overlays([Text(8, 8, "no surface: " + msg[:90], "#ff6b6b", 11)])
        if self._busy:
            self._next()

    def _show_result(self, res: Any) -> None:
        left, right = self._pair
        W = left.shape[1]
        self.image_view.set_image(np.hstack([left, right]) if left.shape == right.shape else left)
        self.image_view.set_overlays(self._overlays(res, W))
        self._show_surface(res)
        f = self.figures
        f.set_figure("Depth", res.depth_mm, "mm", "Pool", precision=3)
        f.set_figure("Width", res.width_mm, "mm", "Pool", precision=2)
        f.set_figure("Length", res.length_mm, "mm", "Pool", precision=2)
        c = res.surface.centre_mm
        f.set_figure("Centre x", _r2(c[0]), "mm", "Pool", precision=2)
        f.set_figure("Centre y", _r2(c[1]), "mm", "Pool", precision=2)
        f.set_figure("Matches", res.matches, "", "Matching")
        f.set_figure("Inliers", res.inliers, "", "Matching")
        f.set_figure("Inlier rate", 100 * res.inlier_rate, "%", "Matching", precision=1)
        f.set_figure("Points", res.points, "", "Matching")
        f.set_figure("Features L/R", f"{res.keypoints['left'].get('described', 0)}/{res.keypoints['right'].get('described', 0)}",
                     "", "Matching")
        st = res.stage_seconds
        f.set_figure("Pair", 1e3 * res.seconds, "ms", "Time", precision=0)
        for name, key in (("Detect", "detect"), ("Describe", "describe"), ("RANSAC", "ransac"), ("Guided", "guided"),
                          ("Surface", "surface")):
            f.set_figure(name, 1e3 * st.get(key, 0.0), "ms", "Time", precision=1)
        f.set_figure("Frames", self.processed, "", "Stream")
        f.set_figure("Dropped", self.dropped, "", "Stream")
        self._update_history()

    def _overlays(self, res: Any, W: int) -> list:
        def lines(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            if len(a) == 0:
                return np.zeros((0, 2))
            seg = np.full((len(a) * 3, 2), np.nan)
            seg[0::3] = a
            seg[1::3] = b + [W, 0]
            return seg

        inl = res.inlier_mask
        out: list = []
        rej_l, rej_r = res.uv_left[~inl], res.uv_right[~inl]
        out.append(Polyline(lines(res.uv_left[inl], res.uv_right[inl]), color="#a033e07a", width=1))
        out.append(Polyline(lines(rej_l, rej_r), color=REJECTED_COLOUR, width=1.5))
        g = res.point_source == 2
        if g.any():
            out.append(Points(res.point_uv_left[g], color=GUIDED_COLOUR, size=2))
            out.append(Points(res.point_uv_right[g] + [W, 0], color=GUIDED_COLOUR, size=2))
        out.append(Points(res.uv_left[inl], color=INLIER_COLOUR, size=4))
        out.append(Points(res.uv_right[inl] + [W, 0], color=INLIER_COLOUR, size=4))
        if len(rej_l):
            out.append(Points(rej_l, color=REJECTED_COLOUR, size=5))
            out.append(Points(rej_r + [W, 0], color=REJECTED_COLOUR, size=5))
        if len(res.pool_contour_left):
            out.append(Polyline(np.asarray(res.pool_contour_left, float), color=EDGE_COLOUR, width=1.5, closed=True))
        out.append(Text(8, 8, f"green: {res.inliers} inliers   red: {int((~inl).sum())} rejected   "
                              f"cyan: {int(g.sum())} guided   yellow: pool edge", "#ffffff", 10))
        return out

    def _show_surface(self, res: Any) -> None:
        S = res.surface
        verts, faces = S.mesh()
        ok = np.isfinite(S.z_mm)
        comp_v = S.completed[ok]
        depth = S.plate_z_mm - verts[:, 2]
        k = np.array([1.0, 1.0, Z_EXAGGERATION])
        shown = verts * k
        if len(faces):
            fc = comp_v[faces].any(axis=1)
            clim = (float(np.nanmin(depth)), float(max(np.nanmax(depth), np.nanmin(depth) + 1e-3)))
            for name, sel, opacity in (("surface", ~fc, 1.0), ("completed", fc, 0.7)):
                if not sel.any():
                    self.scene.remove(name)
                    continue
                mesh = pv.PolyData(shown, np.hstack([np.full((int(sel.sum()), 1), 3), faces[sel]]).ravel())
                mesh.point_data["depth (mm)"] = depth
                self.scene.set_mesh(name, mesh, scalars="depth (mm)", cmap="turbo", clim=clim, opacity=opacity,
                                    smooth_shading=True, show_scalar_bar=(name == "surface"),
                                    scalar_bar_args={"title": "depth below plate (mm)", "color": "#c9d2da",
                                                     "fmt": "%.2f", "n_labels": 5})
        else:
            self.scene.remove("surface")
            self.scene.remove("completed")
        if self.points_box.isChecked() and len(res.xyz_mm):
            self.scene.set_points("points", res.xyz_mm * k + [0, 0, 0.02], color="#f0f0f0", point_size=2)
        else:
            self.scene.remove("points")
        self._show_centre(S, shown, k)
        if not self._view_set and len(shown):
            lo = np.nanmin(shown, axis=0)
            hi = np.nanmax(shown, axis=0)
            mid = (lo + hi) / 2
            span = float(max(np.max(hi[:2] - lo[:2]), 5.0))
            # from the cameras' side (+y, up), slightly along the weld
            self.scene.set_view((mid[0] + 0.35 * span, mid[1] + 0.95 * span, mid[2] + 0.75 * span), tuple(mid), (0, 0, 1))
            self.scene.reset_camera()          # fit everything, keeping that direction
            ball = np.array([S.centre_mm[0], S.centre_mm[1], hi[2] + CENTRE_LIFT + 2 * CENTRE_RADIUS])
            self.fit_camera(np.vstack([shown, ball[None]]))
            self._view_set = True

    def _show_centre(self, S: Any, shown: np.ndarray, k: np.ndarray) -> None:
        """The pool centre: a red ball above the surface (it would be hidden in the bowl), a stem
        down to the centre on the surface, and a label with its position and the depth."""
        c = S.centre_mm * k
        top_z = (float(np.nanmax(shown[:, 2])) if len(shown) else float(c[2])) + CENTRE_LIFT
        ball = np.array([c[0], c[1], top_z])
        self.scene.set_mesh("centre", pv.Sphere(radius=CENTRE_RADIUS, center=tuple(ball)), color="#ff2d2d",
                            smooth_shading=True)
        self.scene.set_mesh("centre_stem", pv.Line(tuple(c), tuple(ball - [0, 0, CENTRE_RADIUS])), color="#ff2d2d",
                            line_width=3)
        text = (f"pool centre  x {_r2(S.centre_mm[0]):+.2f}  y {_r2(S.centre_mm[1]):+.2f} mm\n"
                f"depth {S.depth_mm:.3f} mm")
        self.scene.plotter.add_point_labels(ball[None] + [0, 0, CENTRE_RADIUS], [text], name="centre_label",
                                            font_size=12, text_color="#ffffff", shape_color="#2b0f10",
                                            shape_opacity=0.75, show_points=False, always_visible=True,
                                            reset_camera=False, render=False)
        self.scene.request_render()

    def fit_camera(self, points: np.ndarray) -> float:
        """Aim and narrow the camera so that ``points`` (N, 3, shown units: the surface and the
        centre marker) fill the view for its current aspect ratio: within FIT_BOX of the view
        (normalised -1..1; the bottom is left free for the colour bar, the top for the caption).
        ``reset_camera`` fits a bounding sphere and leaves the surface small; a fixed zoom after
        it cut the surface off in a narrow view. The view direction is kept; the camera and its
        focal point move sideways to centre the surface. Returns the view angle (deg)."""
        cam = self.scene.plotter.camera
        w, h = (int(v) for v in self.scene.plotter.window_size)
        aspect = w / h if h > 0 else 1.0
        P = np.asarray(points, float).reshape(-1, 3)
        P = P[np.all(np.isfinite(P), axis=1)]
        if len(P) == 0:
            return float(cam.view_angle)
        (bx0, bx1), (by0, by1) = FIT_BOX
        pos = np.asarray(cam.position, float)
        foc = np.asarray(cam.focal_point, float)
        T = np.tan(np.radians(cam.view_angle) / 2)
        for _ in range(3):          # centring moves the camera sideways: re-measure
            f = foc - pos
            dist = float(np.linalg.norm(f))
            f /= dist
            up = np.asarray(cam.up, float)
            up = up - f * (up @ f)
            up /= np.linalg.norm(up)
            right = np.cross(f, up)
            rel = P - pos
            d = np.maximum(rel @ f, 1e-6)
            tx, ty = (rel @ right) / d, (rel @ up) / d
            T = max((ty.max() - ty.min()) / (by1 - by0), (tx.max() - tx.min()) / ((bx1 - bx0) * aspect))
            sx = (tx.max() + tx.min()) / 2 - T * aspect * (bx0 + bx1) / 2
            sy = (ty.max() + ty.min()) / 2 - T * (by0 + by1) / 2
            shift = dist * (sx * right + sy * up)
            pos, foc = pos + shift, foc + shift
        angle = float(np.clip(np.degrees(2 * np.arctan(T)), 2.0, 120.0))
        self.scene.plotter.camera_position = [tuple(pos), tuple(foc), tuple(cam.up)]
        cam = self.scene.plotter.camera
        cam.view_angle = angle
        self.scene.plotter.reset_camera_clipping_range()
        self.scene.request_render()
        return angle

    def _update_history(self) -> None:
        if not self.history:
            for c in (self.width_curve, self.length_curve, self.depth_curve):
                c.setData([], [])
            return
        h = np.asarray(self.history, float)
        self.width_curve.setData(h[:, 0], h[:, 1])
        self.length_curve.setData(h[:, 0], h[:, 2])
        self.depth_curve.setData(h[:, 0], h[:, 3])

    def clear_history(self) -> None:
        self.history.clear()
        self._update_history()

    # ---------------------------------------------------------------- lifecycle
    def showEvent(self, event) -> None:  # noqa: N802
        super().showEvent(event)
        if self.result is not None:
            self._show_result(self.result)

    def shutdown(self) -> None:
        """Stop the worker (bounded wait) and release the reconstructors (idempotent)."""
        if getattr(self, "_shut", False):
            return
        self._shut = True
        try:
            self.context.frame_arrived.disconnect(self.on_frame)
        except (RuntimeError, TypeError):
            pass
        self._pending = None
        if self._task is not None:
            self._task.stop(5000)
            self._task = None
        self.engine.close()

    def closeEvent(self, event) -> None:  # noqa: N802
        self.shutdown()
        self.scene.close()
        super().closeEvent(event)


def _r2(v: float) -> float:
    """Rounded to 0.01 without a negative zero (-0.004 shows as 0.00, not -0.00)."""
    return round(float(v), 2) + 0.0


def _factory(context: Any) -> QWidget:
    return PoolMode(context)


MODE = InspectMode(key="pool", title="Weld pool", order=40, factory=_factory,
                   description="3-D weld-pool surface from the stereo pair: matches, inliers, surface, "
                               "depth / width / length and their history.")
