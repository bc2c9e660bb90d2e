"""Calibrate > Light plane: the laser sheet as a plane in the camera frame, from board poses.

With the camera calibrated, the technician shows the board at several poses with the laser line
crossing it: from the simulator ("Simulated poses": the profile sensor's camera and laser and a
3 mm chessboard), from the live source (a laser-off frame followed by a laser-on frame of the
same pose is used as a pair, a laser-on frame alone as a single image), or from a folder of
``NAME_board``/``NAME_laser`` pairs or single images. Every capture is processed in a worker:
board detection, pose by PnP, the stripe inside the board region back-projected onto the board.
The image shows the board outline (blue), the stripe points used (green) and the rest of the
line (grey). From two poses on, the plane is fitted in a worker (robust least squares) and the
3-D view shows every pose's points and the plane; RMS and max point-to-plane distances are
listed per pose; alike poses give a warning (or a refusal when the lines are collinear).
Save writes the versioned JSON (docs/laser.md) and marks the step done.

While no pose is selected (before the first capture, after Clear, or after "Preview") the image
is a preview of what a capture would give, computed in a worker: the next simulated pose, or the
live frames as they arrive with the overlay (board outline, line points, a message) of the
latest processed frame, at most one per PREVIEW_INTERVAL_S.

The plumbing shared with the other board-pose page (tasks, camera resolution, 3-D view, save) is
in ``app.calibrate.pose_capture_page.PoseCapturePage``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtWidgets import (QAbstractItemView, QComboBox, QFileDialog, QGroupBox, QHBoxLayout, QHeaderView, QLabel,
                               QPushButton, QSplitter, QTableWidget, QTableWidgetItem, QVBoxLayout, QWidget)

from app.calibrate.pose_capture_page import PoseCapturePage, error_text
from app.registry import CalibrationStep
from app.workers import run_task
from widgets.image_view import ImageView, Points, Polyline, Text

SOURCES = ("Simulated poses", "Live source", "Image folder")
SIM_TARGET_LABEL = "chessboard 9x6, 3 mm (simulator)"
POSE_COLOURS = ("#4fc3f7", "#ffb74d", "#81c784", "#e57373", "#ba68c8", "#fff176", "#4db6ac", "#f06292",
                "#aed581", "#90a4ae", "#ff8a65", "#9575cd")


# ----------------------------------------------------------------------------- worker functions
def _observe(camera, spec, laser_image, board_image, name):
    """Worker: one view -> (observation, stripe points of the whole image, laser image)."""
    from core.laser.plane import calibration_stripe_params, observe_view, stripe_image_for
    from core.laser.stripe import extract_stripe

    obs, _det = observe_view(camera, spec, laser_image, board_image, name=name)
    allpts = extract_stripe(stripe_image_for(board_image, laser_image), calibration_stripe_params())
    return obs, allpts.uv, laser_image


def _sim_observe(scene, k, camera, name):
    off, on, _truth = scene.render_pair(k)
    return _observe(camera, scene.spec, on, off, name)


def _preview(camera, spec, laser_image, board_image, name):
    """Worker: what a capture of this view would give, for the live overlay.

    Returns a dict: ``image``, ``uv_all`` (the line found in the whole image), ``result`` (the
    capture result of ``_observe`` when the view is usable, else None) and ``message`` (what
    the technician sees: points on the board, or why the view cannot be used)."""
    from core.errors import WeldscopeError
    from core.laser.plane import calibration_stripe_params, stripe_image_for
    from core.laser.stripe import extract_stripe

    try:
        result = _observe(camera, spec, laser_image, board_image, name)
    except WeldscopeError as exc:
        allpts = extract_stripe(stripe_image_for(board_image, laser_image), calibration_stripe_params())
        return {"image": laser_image, "uv_all": allpts.uv, "result": None, "message": str(exc)}
    obs = result[0]
    return {"image": laser_image, "uv_all": result[1], "result": result,
            "message": f"{obs.n_points} line points on the board: ready to capture"}


def _sim_preview(scene, k, camera, name):
    off, on, _truth = scene.render_pair(k)
    return _preview(camera, scene.spec, on, off, name)


#: the live preview processes at most one frame per this many seconds (board detection is slow)
PREVIEW_INTERVAL_S = 1.0
#: the primary button's disabled look (the theme gives primary buttons one colour for all states)
_SAVE_STYLE = ("QPushButton#primaryButton:disabled { background: #262d34; border-color: #2f3741; color: #6c7782; }")


def _folder_observe(camera, spec, folder, progress=None):
    from app.commands.calibrate_light_plane import find_views
    from core.calib.detect import read_image
    from core.errors import CalibrationError, InputError
    from core.progress import report

    views, notes = find_views(folder)
    out, failures = [], dict((n, n) for n in notes)
    for k, (name, bpath, lpath) in enumerate(views):
        report(progress, k / max(len(views), 1), name)
        try:
            laser = read_image(lpath)
            board = read_image(bpath) if bpath is not None else None
            out.append(_observe(camera, spec, laser, board, name))
        except (CalibrationError, InputError) as exc:
            failures[name] = str(exc)
    return out, failures


def _fit(observations):
    from core.laser.plane import fit_light_plane

    return fit_light_plane(list(observations))


# ----------------------------------------------------------------------------- page
class LightPlanePage(PoseCapturePage):
    """The light-plane wizard page (see the module docstring)."""

    calibration_kind = "light_plane"

    def __init__(self, context: Any, parent: QWidget | None = None, sim_poses: int = 8) -> None:
        super().__init__(context, parent)
        self.setObjectName("lightPlanePage")
        self.sim_poses = sim_poses
        self.observations: list = []
        self.images: list[tuple[np.ndarray, np.ndarray]] = []  # (laser image, all stripe uv) per observation
        self.fit = None
        self.fit_error = ""
        self._pending_board = None
        self._preview_result = None   # dict from _preview, for the view shown when no pose is selected
        self._preview_key = None      # what the preview shows: ("sim", k) or ("live", frame index)
        self._capture_after_preview = False
        self._last_preview_t = 0.0
        self._build()
        self.source_combo.setCurrentIndex(0 if self._starts_on_sim() else 1)
        self._on_source()
        self._connect_context()
        self._refresh()
        self._request_preview()

    # ------------------------------------------------------------------ UI
    def _build(self) -> None:
        root = QVBoxLayout(self)
        root.setContentsMargins(4, 4, 4, 4)
        bar = QHBoxLayout()
        bar.addWidget(QLabel("Images from"))
        self.source_combo = QComboBox()
        self.source_combo.addItems(SOURCES)
        self.source_combo.setToolTip("Simulated poses: the simulator's profile sensor and a small chessboard.\n"
                                     "Live source: the active camera; capture a laser-off then a laser-on frame per "
                                     "pose (a pair), or only a laser-on frame that shows the board too.\n"
                                     "Image folder: NAME_board / NAME_laser pairs or single images.")
        self.source_combo.currentIndexChanged.connect(self._on_source)
        bar.addWidget(self.source_combo)
        bar.addWidget(QLabel("Target"))
        self.target_combo = QComboBox()
        self.target_combo.setMinimumWidth(290)
        self.target_combo.currentIndexChanged.connect(self._on_target)
        bar.addWidget(self.target_combo)
        self.capture_button = QPushButton("Capture")
        self.capture_button.setToolTip("Add the current board pose (the line must cross the printed pattern)")
        self.capture_button.clicked.connect(self.capture)
        bar.addWidget(self.capture_button)
        self.folder_button = QPushButton("Load folder…")
        self.folder_button.clicked.connect(self._pick_folder)
        bar.addWidget(self.folder_button)
        self.remove_button = QPushButton("Remove")
        self.remove_button.setToolTip("Remove the selected pose(s)")
        self.remove_button.clicked.connect(self.remove_selected)
        bar.addWidget(self.remove_button)
        self.clear_button = QPushButton("Clear")
        self.clear_button.clicked.connect(self.clear)
        bar.addWidget(self.clear_button)
        bar.addStretch(1)
        self.live_button = QPushButton("Preview")
        self.live_button.setToolTip("Show the next view with its board outline and line (instead of a captured pose)")
        self.live_button.clicked.connect(self.show_preview)
        bar.addWidget(self.live_button)
        self.save_button = QPushButton("Save")
        self.save_button.setObjectName("primaryButton")
        self.save_button.setStyleSheet(_SAVE_STYLE)
        self.save_button.clicked.connect(lambda: self.save())
        bar.addWidget(self.save_button)
        root.addLayout(bar)

        split = QSplitter(Qt.Orientation.Horizontal)
        left = QWidget()
        ll = QVBoxLayout(left)
        ll.setContentsMargins(0, 0, 0, 0)
        self.image_view = ImageView(placeholder="Waiting for an image: the board with the laser line across it")
        ll.addWidget(self.image_view, 3)
        self.pose_table = QTableWidget(0, 5)
        self.pose_table.setHorizontalHeaderLabels(["pose", "line points", "board RMS px", "RMS mm", "max mm"])
        self.pose_table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.Stretch)
        self.pose_table.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.pose_table.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.pose_table.itemSelectionChanged.connect(self._show_selected)
        ll.addWidget(self.pose_table, 1)
        split.addWidget(left)

        right = QWidget()
        rl = QVBoxLayout(right)
        rl.setContentsMargins(0, 0, 0, 0)
        rl.addWidget(self._build_view3d_holder("The 3-D view shows the line points and the fitted plane from two "
                                               "poses on.", word_wrap=True), 3)
        res = QGroupBox("Light plane")
        resl = QVBoxLayout(res)
        self.result_label = QLabel("No plane yet.")
        self.result_label.setWordWrap(True)
        self.result_label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        resl.addWidget(self.result_label)
        self.warning_label = QLabel("")
        self.warning_label.setWordWrap(True)
        self.warning_label.setStyleSheet("color: #e0a000;")
        resl.addWidget(self.warning_label)
        rl.addWidget(res, 1)
        split.addWidget(right)
        split.setSizes([720, 560])
        root.addWidget(split, 1)
        self.status_label = QLabel("")
        self.status_label.setWordWrap(True)
        root.addWidget(self.status_label)
        self._fill_targets()

    def _fill_targets(self) -> None:
        from calibration_targets.spec import standard_targets

        self.target_combo.blockSignals(True)
        self.target_combo.clear()
        self.target_combo.addItem(SIM_TARGET_LABEL, "__sim__")
        for name in standard_targets():
            self.target_combo.addItem(name, name)
        self.target_combo.blockSignals(False)
        self._on_target()

    # ------------------------------------------------------------------ state
    @property
    def is_sim(self) -> bool:
        return self.source_combo.currentText() == SOURCES[0]

    def _preview_running(self) -> bool:
        return self._preview_task is not None and self._preview_task.running

    def _on_source(self) -> None:
        if self.is_sim:
            self.target_combo.setCurrentIndex(0)
        self.folder_button.setVisible(self.source_combo.currentText() == SOURCES[2])
        self.capture_button.setVisible(self.source_combo.currentText() != SOURCES[2])
        self.live_button.setVisible(self.source_combo.currentText() != SOURCES[2])
        self._resolve_camera()
        self._preview_result = None
        self._preview_key = None
        self._refresh()
        if hasattr(self, "pose_table"):
            self._request_preview()

    def _on_target(self) -> None:
        from calibration_targets.spec import find_target
        from core.sim.laser_scenes import sim_plane_target

        key = self.target_combo.currentData()
        self.spec = sim_plane_target() if key == "__sim__" else find_target(key) if key else None
        self._preview_result = None
        self._preview_key = None

    def _camera_changed(self) -> None:
        self._status(self.camera_note, error=self.camera is None)

    def _ensure_scene(self):
        if self.scene is None:
            from core.sim.laser_scenes import LightPlaneScene

            self.scene = LightPlaneScene(n_poses=self.sim_poses, seed=0)
        return self.scene

    def _resolve_camera(self) -> None:
        cam, err = self._load_saved_camera()
        if err is not None:
            self.camera_note = f"camera calibration unreadable: {err}"
        if cam is not None:
            self.camera = cam
            self.camera_note = f"camera: {self.context.calibration_path('camera')}"
            if self.is_sim and cam.size != self._ensure_scene().camera.size:
                self.camera = self.scene.camera
                self.camera_note = ("the saved camera calibration is for another image size; using the simulator's "
                                    "camera for the simulated poses")
        elif self.is_sim:
            self.camera = self._ensure_scene().camera
            self.camera_note = "camera: the simulator's exact camera (no camera calibration saved yet)"
        else:
            self.camera = None
            self.camera_note = "Calibrate the camera first (Calibrate > Camera): the board poses need its intrinsics."

    def _refresh(self) -> None:
        busy = self._busy()
        ok_cam = self.camera is not None
        self.capture_button.setEnabled(ok_cam and not busy)
        self.folder_button.setEnabled(ok_cam and not busy)
        self.remove_button.setEnabled(bool(self.observations) and not busy)
        self.clear_button.setEnabled(bool(self.observations) and not busy)
        self.save_button.setEnabled(self.fit is not None and not busy)
        self.live_button.setEnabled(ok_cam)
        if not self.status_label.text() or self.status_label.text().startswith(("camera", "Calibrate the camera")):
            self._status(self.camera_note, error=not ok_cam)

    # ------------------------------------------------------------------ capture
    def _on_frame(self, frame: Any) -> None:
        self._latest_frame = frame
        if self.is_sim or frame is None or self.source_combo.currentText() != SOURCES[1]:
            return
        if self._showing_preview():
            # every frame is shown; the overlay of the latest processed frame stays on it
            self.image_view.set_image(frame.image)
            self._request_preview()

    # ------------------------------------------------------------------ preview
    def _showing_preview(self) -> bool:
        """The image shows the live/next view (not a captured pose): when no pose is selected."""
        return not self.pose_table.selectedIndexes()

    def show_preview(self) -> None:
        """Back to the live view: deselect the poses and show the next view with its overlay."""
        self.pose_table.clearSelection()
        self._draw_preview()
        self._request_preview()

    def _request_preview(self) -> None:
        """Start a preview of the next simulated pose, or of the latest live frame (throttled)."""
        import time

        if self.camera is None or self.spec is None or self._preview_running() or not self._showing_preview():
            return
        if not self.isVisible():  # another page or workspace is shown: no background work (showEvent asks again)
            return
        if self._busy():
            return
        if self.is_sim:
            scene = self._ensure_scene()
            k = len(self.observations) % len(scene.poses)
            if self._preview_key == ("sim", k):
                return
            key = ("sim", k)
            self._preview_task = run_task(self, _sim_preview, scene, k, self.camera,
                                          f"sim pose {len(self.observations) + 1}",
                                          on_done=lambda r, key=key: self._preview_done(key, r),
                                          on_error=self._preview_failed)
            self._refresh()
            return
        if self.source_combo.currentText() != SOURCES[1]:
            return
        fr = self._latest_frame
        now = time.monotonic()
        if fr is None or now - self._last_preview_t < PREVIEW_INTERVAL_S:
            return
        key = ("live", getattr(fr, "index", None))
        if key == self._preview_key:
            return
        self._last_preview_t = now
        self._preview_task = run_task(self, _preview, self.camera, self.spec, fr.image.copy(), None, "this view",
                                      on_done=lambda r, key=key: self._preview_done(key, r),
                                      on_error=self._preview_failed)

    def _preview_done(self, key, result: dict) -> None:
        self._preview_task = None
        if key[0] != ("sim" if self.is_sim else "live"):
            # started before the source changed: not what the page shows now
            self._capture_after_preview = False
            self._request_preview()
            return
        self._preview_key = key
        self._preview_result = result
        if self._capture_after_preview:
            self._capture_after_preview = False
            if result.get("result") is not None:
                self._preview_key = None
                self._preview_result = None
                self._observed(result["result"])
                return
            self._status(result["message"], error=True)
        if self._showing_preview():
            self._draw_preview()
        self._refresh()

    def _preview_failed(self, exc, tb) -> None:
        self._preview_task = None
        self._capture_after_preview = False
        self._preview_result = {"image": None, "uv_all": np.zeros((0, 2)), "result": None,
                                "message": f"Preview failed: {exc}"}
        self._refresh()

    def _draw_preview(self) -> None:
        pr = self._preview_result
        if pr is None:
            return
        if pr["image"] is not None and (self.is_sim or self._latest_frame is None):
            self.image_view.set_image(pr["image"])
        over = [Points(np.asarray(pr["uv_all"]), "#9e9e9e", 2)]
        res = pr["result"]
        ok = res is not None
        if ok:
            o = res[0]
            poly = np.asarray(o.board_polygon_px)
            over += [Polyline(poly, "#4fc3f7", 2, closed=True), Points(np.asarray(o.stripe_uv), "#00ff66", 3)]
        label = ("Next pose: " if self.is_sim else "Live: ") + pr["message"]
        over.append(Text(12.0, 28.0, label[:110], "#00ff66" if ok else "#ffb74d"))
        self.image_view.set_overlays(over)

    def capture(self) -> None:
        """Add the next pose (simulated, or the live source's latest frame)."""
        if self._busy() or self._capture_after_preview or self.camera is None or self.spec is None:
            return
        if self.is_sim:
            scene = self._ensure_scene()
            k = len(self.observations) % len(scene.poses)
            name = f"sim pose {len(self.observations) + 1}"
            if self._preview_running():
                # the preview is measuring exactly this pose: take its result when it arrives
                self._capture_after_preview = True
                self._status(f"Measuring {name}…")
                return
            pr = self._preview_result
            if self._preview_key == ("sim", k) and pr is not None and pr.get("result") is not None:
                self._preview_key = None
                self._preview_result = None
                self._observed(pr["result"])
                return
            self._status(f"Rendering and measuring {name}…")
            self._start(_sim_observe, scene, k, self.camera, name, on_done=self._observed)
        else:
            fr = self._latest_frame
            if fr is None:
                self._status("No frame from the live source yet.", error=True)
                return
            if fr.meta.get("laser_on") is False:
                self._pending_board = (fr.image.copy(), fr.meta.get("pose_index"))
                self._status("Laser-off image kept. Switch the laser on (same pose) and capture again.")
                return
            board = None
            if self._pending_board is not None:
                img, pose = self._pending_board
                if pose is None or pose == fr.meta.get("pose_index"):
                    board = img
                self._pending_board = None
            name = f"live pose {len(self.observations) + 1}" + (" (pair)" if board is not None else "")
            self._start(_observe, self.camera, self.spec, fr.image.copy(), board, name, on_done=self._observed)

    def load_folder(self, folder: str | Path) -> None:
        if self._busy() or self.camera is None or self.spec is None:
            return
        self._status(f"Reading {folder}…")
        self._start(_folder_observe, self.camera, self.spec, str(folder), on_done=self._folder_done)

    def _pick_folder(self) -> None:
        d = QFileDialog.getExistingDirectory(self, "Folder of light-plane images")
        if d:
            self.load_folder(d)

    def _observed(self, result) -> None:
        """A capture's result, from its task or from the preview that measured the same view."""
        obs, uv_all, image = result
        self._task = None
        self.observations.append(obs)
        self.images.append((image, uv_all))
        self._status(f"{obs.name}: {obs.n_points} line points on the board (of {obs.n_stripe} found), "
                     f"board RMS {obs.reprojection_rms_px:.2f} px.")
        self._after_change(select=len(self.observations) - 1)

    def _folder_done(self, result) -> None:
        items, failures = result
        for obs, uv_all, image in items:
            self.observations.append(obs)
            self.images.append((image, uv_all))
        msg = f"{len(items)} poses read."
        if failures:
            msg += " Not used: " + "; ".join(str(m) for m in failures.values())
        self._status(msg, error=bool(failures) and not items)
        self._after_change(select=len(self.observations) - 1)

    def remove_selected(self) -> None:
        rows = sorted({i.row() for i in self.pose_table.selectedIndexes()}, reverse=True)
        for r in rows:
            del self.observations[r]
            del self.images[r]
        self._after_change()

    def clear(self) -> None:
        self.observations.clear()
        self.images.clear()
        self.fit = None
        self._after_change()

    def _after_change(self, select: int | None = None) -> None:
        self.fit = None
        self.fit_error = ""
        self._fill_table()
        if select is not None and 0 <= select < self.pose_table.rowCount():
            self.pose_table.selectRow(select)
        if len([o for o in self.observations if o.n_points >= 3]) >= 2:
            self.fit_plane()
        else:
            self.result_label.setText("No plane yet: capture at least two poses (three or more at different tilts "
                                      "and distances are recommended).")
            self.warning_label.setText("")
            self._draw_3d()
        self._refresh()
        if self._showing_preview():
            if self._preview_result is not None:
                self._draw_preview()
            else:
                self.image_view.set_overlays([])
            self._request_preview()

    # ------------------------------------------------------------------ fit
    def fit_plane(self) -> None:
        if self._busy():
            return
        self._start(_fit, list(self.observations), on_done=self._fit_done, on_error=self._fit_failed)

    def _fit_done(self, fit) -> None:
        self.fit = fit
        n = fit.plane.normal
        self.result_label.setText(
            f"RMS {fit.rms_mm:.4f} mm, max {fit.max_mm:.4f} mm (point to plane) over {fit.n_inliers} of "
            f"{fit.n_points} points from {len(fit.per_pose)} poses.\n"
            f"Normal ({n[0]:.4f}, {n[1]:.4f}, {n[2]:.4f}), distance {fit.plane.distance_mm:.3f} mm (camera frame); "
            f"triangulation angle {fit.triangulation_deg:.1f} deg.")
        self.warning_label.setText("\n".join("⚠ " + w for w in fit.warnings))
        self._fill_table()
        self._draw_3d()
        self._refresh()
        self._request_preview()

    def _fit_failed(self, exc, tb) -> None:
        self.fit = None
        self.fit_error = str(exc)
        self.result_label.setText("No plane.")
        self.warning_label.setText("⚠ " + error_text(exc))
        self._draw_3d()

    # ------------------------------------------------------------------ views
    def _fill_table(self) -> None:
        per = {p["name"]: p for p in (self.fit.per_pose if self.fit is not None else [])}
        self.pose_table.setRowCount(len(self.observations))
        for r, o in enumerate(self.observations):
            p = per.get(o.name, {})
            vals = [o.name, f"{o.n_points}", f"{o.reprojection_rms_px:.2f}",
                    f"{p['rms_mm']:.4f}" if p else "–", f"{p['max_mm']:.4f}" if p else "–"]
            for c, v in enumerate(vals):
                item = QTableWidgetItem(v)
                if c == 0:
                    item.setForeground(Qt.GlobalColor.black)
                    item.setBackground(_qcolor(POSE_COLOURS[r % len(POSE_COLOURS)], 200))
                self.pose_table.setItem(r, c, item)

    def _show_selected(self) -> None:
        rows = sorted({i.row() for i in self.pose_table.selectedIndexes()})
        if not rows or rows[0] >= len(self.images):
            return
        r = rows[0]
        image, uv_all = self.images[r]
        o = self.observations[r]
        self.image_view.set_image(image)
        poly = np.asarray(o.board_polygon_px)
        self.image_view.set_overlays([
            Points(np.asarray(uv_all), "#9e9e9e", 2),
            Polyline(poly, "#4fc3f7", 2, closed=True),
            Points(np.asarray(o.stripe_uv), "#00ff66", 3),
            Text(float(poly[:, 0].min()), float(poly[:, 1].min()) - 8, f"{o.name}: {o.n_points} points", "#ffffff"),
        ])

    def _draw_3d(self) -> None:
        if not self.observations:
            if self._scene3d is not None:
                for name in list(self._scene3d.names()):
                    self._scene3d.remove(name)
            return
        s = self._ensure_scene3d()
        if s is None:
            return
        import pyvista as pv

        for name in list(s.names()):
            if name.startswith("pose "):
                s.remove(name)
        for k, o in enumerate(self.observations):
            if o.n_points:
                s.set_points(f"pose {k}", o.points_cam, color=POSE_COLOURS[k % len(POSE_COLOURS)], point_size=6)
        pts = np.vstack([o.points_cam for o in self.observations if o.n_points])
        if self.fit is not None:
            pl = self.fit.plane
            c = pts.mean(axis=0)
            c = c - pl.signed_distance(c[None])[0] * pl.normal
            size = float(np.ptp(pts, axis=0).max()) * 1.3 + 1.0
            s.set_mesh("plane", pv.Plane(center=c, direction=pl.normal, i_size=size, j_size=size), color="#7e8ea0",
                       opacity=0.35, show_edges=True, edge_color="#aab6c4")
            if self.fit.inliers.size and (~self.fit.inliers).any():
                s.set_points("outliers", self.fit.points[~self.fit.inliers], color="#ff5252", point_size=6)
            elif "outliers" in s.names():
                s.remove("outliers")
        else:
            for name in ("plane", "outliers"):
                if name in s.names():
                    s.remove(name)
        # seen from beside the camera (camera frame: x right, y down, z forward), fitted to the points
        c = pts.mean(axis=0)
        span = float(np.ptp(pts, axis=0).max()) + 1.0
        s.set_view(c + np.array([1.0, -1.2, -1.6]) * span, c, (0, -1, 0))
        s.reset_camera()

    # ------------------------------------------------------------------ save
    def save(self, path: str | Path | None = None) -> Path | None:
        from core.laser.plane_file import light_plane_dict, save_light_plane

        if self.fit is None:
            self._status("Nothing to save: fit a plane first (two or more poses).", error=True)
            return None
        p = self._save_path(path)
        doc = light_plane_dict(self.fit, self.camera, self.observations,
                               target=self.spec.to_dict() if self.spec else {},
                               camera_file=str(self.context.calibration_path("camera") or ""),
                               inputs={"source": self.source_combo.currentText(),
                                       "poses": [o.name for o in self.observations]})
        if not self._write_calibration(p, save_light_plane, doc):
            return None
        self._status(f"Saved {p}.")
        return p

    def showEvent(self, event) -> None:  # noqa: N802
        super().showEvent(event)
        self._request_preview()


def _qcolor(hex_colour: str, alpha: int):
    from PySide6.QtGui import QColor

    c = QColor(hex_colour)
    c.setAlpha(alpha)
    return c


def make_page(context: Any) -> LightPlanePage:
    return LightPlanePage(context)


STEP = CalibrationStep(
    key="light_plane",
    title="Light plane",
    order=20,
    factory=make_page,
    depends_on=("camera",),
    description="The laser sheet as a plane in the camera frame: show the board at several poses with the line "
                "across it; the plane is fitted robustly with its residuals.",
)
