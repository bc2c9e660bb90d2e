"""Inspect > Profile: the live laser stripe, the live 3-D profile (mm) and the growing scan.

Every frame of the active source goes through ``ProfileProcessor.feed`` - in the source's
reader thread when the main window's SourceRunner is there (every frame, also those the GUI
drops), else in the GUI thread - : stripe centre (core.laser.stripe), rays and light plane
(core.laser.profile), and the scan (core.laser.scan): robot poses with the hand-eye calibration
when the frame carries ``T_base_flange``, else the encoder (``encoder_mm``), else a constant
speed. The scan restarts when the encoder runs backwards (a looping simulation, a rewound
replay) or on "Clear scan".

The image shows the stripe points (green; saturated, weak or doubled points in orange). The 3-D
view shows the scan so far coloured by height, the current profile (yellow) and, when "Height
map" is ticked, the regular height map (core.surface.heightmap.HeightMap) instead of the points.

Calibration: the saved camera and light-plane files (checked to belong together). Without them,
on the simulated cell or concave workpiece, the simulator's exact camera and plane are used and
the status line says so; on a real source the page asks for the calibrations and shows the
stripe only.
"""
from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QFrame, QHBoxLayout, QLabel, QPushButton,
                               QSplitter, QVBoxLayout, QWidget)

from app.registry import InspectMode
from widgets.image_view import ImageView, Points, Text

SIM_SCENES = ("cell", "concave")
SCAN_MODES = ("auto", "encoder", "speed", "robot")
MAX_VIEW_POINTS = 250_000
VIEW_UPDATE_MS = 200


class ProfileProcessor:
    """Stripe -> profile -> scan for every frame; thread-safe (feed in any thread, read in the GUI)."""

    def __init__(self, max_points: int = 3_000_000) -> None:
        self._lock = threading.Lock()
        self.max_points = max_points
        self.camera = None
        self.plane = None
        self.T_cam_sensor = None
        self.T_flange_cam = None
        self.label = ""
        self.mode_pref = "auto"
        self.speed_mm_s = 10.0
        self.auto_sim = True
        self._scan = None
        self._scan_mode = ""
        self._last_enc: float | None = None
        self._latest: dict | None = None
        self.version = 0
        self.errors = ""

    # ---- configuration (GUI thread)
    def configure(self, camera, plane, T_flange_cam=None, label: str = "") -> None:
        from core.laser.profile import sensor_frame

        with self._lock:
            self.camera, self.plane, self.T_flange_cam, self.label = camera, plane, T_flange_cam, label
            self.T_cam_sensor = sensor_frame(plane) if plane is not None else None
            self._reset()

    def set_mode(self, mode: str, speed_mm_s: float | None = None) -> None:
        with self._lock:
            self.mode_pref = mode
            if speed_mm_s:
                self.speed_mm_s = float(speed_mm_s)
            self._reset()

    def clear(self) -> None:
        with self._lock:
            self._reset()

    def _reset(self) -> None:
        self._scan = None
        self._scan_mode = ""
        self._last_enc = None
        self.version += 1

    # ---- per frame (any thread)
    def feed(self, frame: Any) -> None:
        from core.laser.profile import reconstruct_profile
        from core.laser.stripe import extract_stripe

        meta = frame.meta or {}
        if self.plane is None and self.auto_sim and meta.get("scene") in SIM_SCENES:
            self._configure_sim()
        t0 = time.perf_counter()
        st = extract_stripe(frame.image)
        t1 = time.perf_counter()
        with self._lock:
            camera, plane, T = self.camera, self.plane, self.T_cam_sensor
        prof = None
        if camera is not None and plane is not None and len(st):
            h, w = frame.image.shape[:2]
            if (w, h) == camera.size:
                prof = reconstruct_profile(camera, plane, st, T)
                self.errors = ""
            else:
                self.errors = (f"The images are {w}x{h} px but the camera calibration is for "
                               f"{camera.size[0]}x{camera.size[1]} px.")
        t2 = time.perf_counter()
        placed = None
        mode = ""
        if prof is not None and len(prof):
            with self._lock:
                mode = self._pick_mode(meta)
                if mode:
                    placed = self._add(prof, meta, frame, mode)
        with self._lock:
            self._latest = {"index": frame.index, "uv": st.uv, "flags": st.flags, "n": len(st),
                            "profile_sensor": None if prof is None else prof.points_sensor,
                            "profile_scan": placed, "stripe_ms": 1e3 * (t1 - t0), "profile_ms": 1e3 * (t2 - t1),
                            "mode": mode, "channel": st.channel}
            self.version += 1

    def _configure_sim(self) -> None:
        from core.laser.plane import LightPlane
        from core.sim.profile_sensor import ProfileSensorRig

        rig = ProfileSensorRig()
        n, d = rig.light_plane_cam()
        self.configure(rig.camera, LightPlane(n, d), None,
                       "simulator's exact camera and light plane (no calibration saved)")

    def _pick_mode(self, meta: dict) -> str:
        pref = self.mode_pref
        has_robot = meta.get("T_base_flange") is not None and self.T_flange_cam is not None
        if pref == "robot":
            return "robot" if has_robot else ""
        if pref == "encoder":
            return "encoder" if meta.get("encoder_mm") is not None else ""
        if pref == "speed":
            return "speed"
        if has_robot:
            return "robot"
        return "encoder" if meta.get("encoder_mm") is not None else "speed"

    def _add(self, prof, meta: dict, frame: Any, mode: str) -> np.ndarray:
        from core.laser.scan import ScanAssembler

        enc = meta.get("encoder_mm")
        if mode == "encoder" and self._last_enc is not None and enc is not None and float(enc) < self._last_enc - 1e-6:
            self._scan = None  # the pass restarted
        if self._scan is None or self._scan_mode != mode:
            self._scan = ScanAssembler(self.T_cam_sensor, mode=mode, speed_mm_s=self.speed_mm_s,
                                       T_flange_cam=self.T_flange_cam, max_points=self.max_points)
            self._scan_mode = mode
        if enc is not None:
            self._last_enc = float(enc)
        return self._scan.add(prof, meta, t_s=frame.t_s, index=frame.index)

    # ---- reading (GUI thread)
    def latest(self) -> dict | None:
        with self._lock:
            return self._latest

    def cloud(self) -> np.ndarray:
        with self._lock:
            return self._scan.cloud() if self._scan is not None else np.zeros((0, 3))

    def scan_info(self) -> tuple[str, int]:
        with self._lock:
            return (self._scan_mode, self._scan.n_profiles) if self._scan is not None else ("", 0)


class ProfileModePage(QWidget):
    """The Profile inspect mode (see the module docstring)."""

    def __init__(self, context: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("profileMode")
        self.context = context
        self.proc = ProfileProcessor()
        self._shown_version = -1
        self._scene_version = -1
        self._hm_time = 0.0
        self._build()
        self.resolve_calibration()
        runner = getattr(context, "source_runner", None)
        self._fed_by_runner = runner is not None and hasattr(runner, "add_processor")
        if self._fed_by_runner:
            runner.add_processor(self.proc.feed)
        if hasattr(context, "frame_arrived"):
            context.frame_arrived.connect(self.on_frame)
        if hasattr(context, "calibration_changed"):
            context.calibration_changed.connect(lambda kind: self.resolve_calibration()
                                                if kind in ("camera", "light_plane", "hand_eye") else None)
        self._timer = QTimer(self)
        self._timer.setInterval(VIEW_UPDATE_MS)
        self._timer.timeout.connect(self.update_views)
        self._timer.start()

    # ------------------------------------------------------------------ UI
    def _build(self) -> None:
        root = QVBoxLayout(self)
        root.setContentsMargins(4, 4, 4, 4)
        bar = QFrame()
        bar.setObjectName("modeBar")
        bl = QHBoxLayout(bar)
        bl.setContentsMargins(4, 2, 4, 2)
        bl.addWidget(QLabel("Scan from"))
        self.mode_combo = QComboBox()
        self.mode_combo.addItems(SCAN_MODES)
        self.mode_combo.setToolTip("auto: robot poses (with the hand-eye calibration) when frames carry them, else "
                                   "the encoder, else a constant speed")
        self.mode_combo.currentTextChanged.connect(self._on_mode)
        bl.addWidget(self.mode_combo)
        self.speed_spin = QDoubleSpinBox()
        self.speed_spin.setRange(0.1, 2000.0)
        self.speed_spin.setValue(10.0)
        self.speed_spin.setSuffix(" mm/s")
        self.speed_spin.setToolTip("travel speed for a constant-speed scan")
        self.speed_spin.valueChanged.connect(self._on_mode)
        bl.addWidget(self.speed_spin)
        self.clear_button = QPushButton("Clear scan")
        self.clear_button.clicked.connect(self.clear_scan)
        bl.addWidget(self.clear_button)
        self.heightmap_box = QCheckBox("Height map")
        self.heightmap_box.setToolTip("show the regular height map (0.2 mm grid) instead of the points")
        self.heightmap_box.toggled.connect(lambda _v: self._invalidate_scene())
        bl.addWidget(self.heightmap_box)
        self.sim_button = QPushButton("Simulated cell")
        self.sim_button.setToolTip("run the simulated profile sensor over a weld bead")
        self.sim_button.clicked.connect(lambda: self.context.request_source("sim:cell"))
        bl.addWidget(self.sim_button)
        bl.addStretch(1)
        self.stats_label = QLabel("")
        bl.addWidget(self.stats_label)
        root.addWidget(bar)
        split = QSplitter(Qt.Orientation.Horizontal)
        self.image_view = ImageView(placeholder="Waiting for frames (choose a source, or 'Simulated cell')")
        split.addWidget(self.image_view)
        self.view_holder = QWidget()
        QVBoxLayout(self.view_holder).setContentsMargins(0, 0, 0, 0)
        split.addWidget(self.view_holder)
        split.setSizes([640, 640])
        root.addWidget(split, 1)
        self.status_label = QLabel("")
        self.status_label.setWordWrap(True)
        root.addWidget(self.status_label)
        self.scene3d = None
        try:
            from widgets.scene3d import Scene3D

            self.scene3d = Scene3D()
            self.view_holder.layout().addWidget(self.scene3d)
        except Exception as exc:  # noqa: BLE001 - no OpenGL: the rest still works
            self.view_holder.layout().addWidget(QLabel(f"3-D view unavailable: {exc}"))

    # ------------------------------------------------------------------ calibration
    def resolve_calibration(self) -> None:
        """Load the camera, light-plane and hand-eye files from the context (checked together)."""
        from core.errors import WeldscopeError

        cam, plane, T_fc, note = None, None, None, ""
        try:
            cam = self.context.load_camera() if hasattr(self.context, "load_camera") else None
            lp_path = self.context.calibration_path("light_plane") if hasattr(self.context, "calibration_path") else None
            if cam is not None and lp_path is not None:
                from core.laser.plane_file import load_light_plane

                plane = load_light_plane(lp_path, camera=cam).plane
                note = f"calibration: {lp_path.name} with the saved camera calibration"
            he = self.context.calibration_path("hand_eye") if hasattr(self.context, "calibration_path") else None
            if he is not None:
                try:
                    from core.calib.hand_eye_file import load_hand_eye

                    T_fc = getattr(load_hand_eye(he), "T_flange_cam", None)
                except Exception:  # noqa: BLE001 - robot scans just stay unavailable
                    T_fc = None
        except WeldscopeError as exc:
            note = f"calibration problem: {exc}"
            cam, plane = None, None
        if plane is None:
            self.proc.auto_sim = True
            self.proc.configure(None, None, None, "")
            self.calibration_note = note or ("No light-plane calibration: the stripe is shown; for 3-D profiles calibrate "
                                             "the camera and the light plane (on the simulated cell the simulator's "
                                             "exact calibration is used).")
        else:
            self.proc.auto_sim = False
            self.proc.configure(cam, plane, T_fc, note)
            self.calibration_note = note
        self._invalidate_scene()

    # ------------------------------------------------------------------ actions
    def _on_mode(self, *_a) -> None:
        self.proc.set_mode(self.mode_combo.currentText(), self.speed_spin.value())
        self._invalidate_scene()

    def clear_scan(self) -> None:
        self.proc.clear()
        self._invalidate_scene()

    def _invalidate_scene(self) -> None:
        self._scene_version = -1

    # ------------------------------------------------------------------ frames
    def on_frame(self, frame: Any) -> None:
        if frame is None:
            return
        if not self._fed_by_runner:
            self.proc.feed(frame)  # no reader thread: process here (tests, standalone use)
        self.image_view.set_image(frame.image)
        self._frame_index = frame.index
        self._update_overlay()

    def _update_overlay(self) -> None:
        r = self.proc.latest()
        if r is None:
            return
        uv, flags = r["uv"], r["flags"]
        good = flags == 0
        ov = [Points(uv[good], "#00ff66", 3)]
        if (~good).any():
            ov.append(Points(uv[~good], "#ff9800", 4))
        ov.append(Text(8, 8, f"{r['n']} stripe points, {r['stripe_ms']:.1f} ms", "#ffffff"))
        self.image_view.set_overlays(ov)

    def update_views(self) -> None:
        """Timer: status line and the 3-D view (only when something changed)."""
        r = self.proc.latest()
        mode, n_prof = self.proc.scan_info()
        label = self.proc.label or self.calibration_note
        err = self.proc.errors
        self.status_label.setText((err + "  " if err else "") + label)
        self.status_label.setStyleSheet("color: #ff6b6b;" if err else "")
        if r is not None:
            self.stats_label.setText(f"stripe {r['stripe_ms']:.1f} ms, profile {r['profile_ms']:.1f} ms | "
                                     f"scan: {mode or '-'}, {n_prof} profiles")
        if self.scene3d is None or not self.isVisible() or self.proc.version == self._scene_version:
            return
        self._scene_version = self.proc.version
        self._draw(r)

    def _draw(self, r: dict | None) -> None:
        s = self.scene3d
        cloud = self.proc.cloud()
        if self.heightmap_box.isChecked() and len(cloud):
            if "cloud" in s.names():
                s.remove("cloud")
            if time.perf_counter() - self._hm_time > 0.5:
                self._hm_time = time.perf_counter()
                self._draw_heightmap(cloud)
        else:
            if "heightmap" in s.names():
                s.remove("heightmap")
            if len(cloud):
                if len(cloud) > MAX_VIEW_POINTS:
                    cloud = cloud[:: int(np.ceil(len(cloud) / MAX_VIEW_POINTS))]
                s.set_points("cloud", cloud, scalars=cloud[:, 2], point_size=2, cmap="viridis", show_scalar_bar=False)
            elif "cloud" in s.names():
                s.remove("cloud")
        cur = None if r is None else (r["profile_scan"] if r["profile_scan"] is not None else r["profile_sensor"])
        if cur is not None and len(cur):
            s.set_points("profile", cur, color="#ffeb3b", point_size=4)
            if not getattr(self, "_view_set", False):
                c = np.nanmean(cur, axis=0)
                span = float(np.ptp(cur[:, 0])) + 1.0
                s.set_view(c + np.array([0.6, -1.4, 0.9]) * span, c, (0, 0, 1))
                s.reset_camera()
                self._view_set = True
        elif "profile" in s.names():
            s.remove("profile")

    def _draw_heightmap(self, cloud: np.ndarray) -> None:
        import pyvista as pv

        from core.laser.scan import heightmap_from_points

        y = np.unique(np.round(cloud[:, 1], 3))
        dy = float(np.median(np.diff(y))) if len(y) > 2 else 0.2
        hm = heightmap_from_points(cloud, 0.2, max(dy, 0.05))
        self.heightmap = hm
        if hm.shape[0] < 2 or hm.shape[1] < 2:
            return
        xx, yy = np.meshgrid(hm.x_mm, hm.y_mm)
        z = hm.z_mm
        grid = pv.StructuredGrid(xx, yy, np.nan_to_num(z, nan=float(np.nanmin(z))))
        grid.point_data["height_mm"] = z.ravel(order="F")
        self.scene3d.set_mesh("heightmap", grid, scalars="height_mm", cmap="viridis", nan_opacity=0.0,
                              show_scalar_bar=False)

    def closeEvent(self, event) -> None:  # noqa: N802
        self._timer.stop()
        runner = getattr(self.context, "source_runner", None)
        if runner is not None and hasattr(runner, "remove_processor"):
            runner.remove_processor(self.proc.feed)
        if self.scene3d is not None:
            self.scene3d.close()
        super().closeEvent(event)


def make_mode(context: Any) -> ProfileModePage:
    return ProfileModePage(context)


MODE = InspectMode(
    key="profile",
    title="Profile",
    order=10,
    factory=make_mode,
    description="Live laser stripe, live 3-D profile (mm) and the scan growing into a point cloud / height map.",
)
