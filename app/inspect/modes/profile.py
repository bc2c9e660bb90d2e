"""Inspect > Profile: the live laser stripe, the live 3-D profile (mm) and the growing scan.

Every frame is measured once by the shared live laser pipeline (``app.live.laser_processor``:
stripe centre, rays and light plane, per-column flags) - in the source's reader thread when the
main window's SourceRunner is there (every frame, also those the GUI drops), else in the GUI
thread. ``ProfileProcessor.feed`` takes the measured profile and grows this page's scan
(core.laser.scan): robot poses with the hand-eye calibration when the frame carries
``T_base_flange``, else the encoder (``encoder_mm``), else a constant speed. The scan restarts
when the encoder runs backwards (a looping simulation, a rewound replay) or on "Clear scan".

The image shows the stripe points (green; saturated, weak or doubled points in orange). The 3-D
view shows the scan so far coloured by height, the current profile (yellow) and, when "Height
map" is ticked, the regular height map (core.surface.heightmap.HeightMap) instead of the points.

"Save scan..." stores the scan as a scan session (``core.io.scan_session.write_scan_session``,
indexed in the catalog, listed in Review): points (measured, plus the lost columns repaired by
paper 001's model with the measured intensity, flagged ``repaired``), the height map, the
repaired cells and the roughness report (``analyse_heightmap``). The work runs in a worker.

Calibration: the saved camera and light-plane files (checked to belong together). Without them,
on the simulated cell or concave workpiece, the simulator nominal calibration (its exact camera
and plane) is used and the status line says so; on a real source the page asks for the
calibrations and shows the stripe only.
"""
from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QFileDialog, QFrame, QHBoxLayout, QLabel,
                               QPushButton, QSplitter, QVBoxLayout, QWidget)

from app.registry import InspectMode
from widgets.image_view import ImageView, Points, Text

SIM_SCENES = ("cell", "concave")
SCAN_MODES = ("auto", "encoder", "speed", "robot")
MAX_VIEW_POINTS = 250_000
VIEW_UPDATE_MS = 200
SAVE_DX_MM = 0.05          #: height-map / repair grid spacing of a saved scan (the grading's spacing)
MAX_ROWS = 6000            #: profiles kept for "Save scan" (float32 per column: ~16 kB each at 1280 px)


def scan_session_api() -> tuple[Any, Any, str]:
    """(write_scan_session, analyse_heightmap or None, why not) from core.io.scan_session."""
    try:
        from core.io import scan_session as ss
    except ImportError as exc:
        return None, None, f"scan sessions are not available in this installation ({exc})"
    write = getattr(ss, "write_scan_session", None)
    if write is None:
        return None, None, "core.io.scan_session has no write_scan_session yet"
    return write, getattr(ss, "analyse_heightmap", None), ""


class ProfileProcessor:
    """Measured profile (from the shared laser pipeline) -> this page's scan; thread-safe (feed in
    any thread, read in the GUI thread)."""

    def __init__(self, pipeline: Any = None, max_points: int = 3_000_000, max_rows: int = MAX_ROWS) -> None:
        self._lock = threading.Lock()
        self.pipeline = pipeline
        self.max_points = max_points
        self.max_rows = max_rows
        self.mode_pref = "auto"
        self.speed_mm_s = 10.0
        self._cal = None               # LaserCalibration of the last measured frame
        self._scan = None
        self._scan_mode = ""
        self._rows: list = []
        self._last_enc: float | None = None
        self._latest: dict | None = None
        self.version = 0
        self.errors = ""

    # ---- calibration in use (the pipeline's)
    def _current_cal(self):
        files = getattr(self.pipeline, "files_profiler", None)
        if files is not None:
            return files.calibration
        return self._cal

    @property
    def camera(self):
        c = self._current_cal()
        return c.camera if c is not None else None

    @property
    def plane(self):
        c = self._current_cal()
        return c.plane if c is not None else None

    @property
    def T_flange_cam(self):
        c = self._current_cal()
        return c.T_flange_cam if c is not None else None

    @property
    def label(self) -> str:
        c = self._current_cal()
        if c is None:
            return ""
        if c.nominal:
            return ("simulator nominal calibration: the simulator's exact camera and light plane"
                    + (f" of scene {c.scene}" if c.scene else "") + " (no calibration saved)")
        return f"measured with {c.describe()}"

    # ---- configuration (GUI thread)
    def calibration_changed(self) -> None:
        with self._lock:
            self._cal = None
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
        self._rows = []
        self._last_enc = None
        self.version += 1

    # ---- per frame (any thread)
    def feed(self, frame: Any) -> None:
        from core.errors import InputError
        from core.laser.live import ProfileRow
        from core.laser.stripe import extract_stripe

        meta = frame.meta or {}
        lp = self.pipeline.process(frame) if self.pipeline is not None else None
        prof = placed = None
        mode = ""
        if lp is None:
            # not measured (no calibration for this source): the stripe only
            t0 = time.perf_counter()
            try:
                st = extract_stripe(frame.image)
            except InputError as exc:
                self.errors = str(exc)
                return
            stripe_ms, profile_ms = 1e3 * (time.perf_counter() - t0), 0.0
            self.errors = getattr(self.pipeline, "frame_problem", "") if self.pipeline is not None else ""
        else:
            st, prof = lp.stripe, lp.profile
            stripe_ms, profile_ms = lp.stripe_ms, lp.profile_ms
            self.errors = ""
            cal = lp.meta.get("calibration")
            with self._lock:
                if cal is not self._cal:
                    self._cal = cal
                    self._reset()
                if len(prof):
                    mode = self._pick_mode(meta)
                    if mode:
                        placed = self._add(prof, meta, frame, mode)
                        enc = meta.get("encoder_mm")
                        self._rows.append(ProfileRow.from_live(
                            lp, float(enc) if isinstance(enc, (int, float)) else None, meta.get("T_base_flange"),
                            float(frame.t_s)))
                        if len(self._rows) > self.max_rows:
                            del self._rows[0]
        with self._lock:
            self._latest = {"index": frame.index, "uv": st.uv, "flags": st.flags, "n": len(st),
                            "profile_sensor": None if prof is None else prof.points_sensor,
                            "profile_scan": placed, "stripe_ms": stripe_ms, "profile_ms": profile_ms,
                            "mode": mode, "channel": st.channel}
            self.version += 1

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

    def _assembler(self, mode: str):
        from core.laser.scan import ScanAssembler
        from core.laser.profile import sensor_frame

        cal = self._cal
        return ScanAssembler(sensor_frame(cal.plane), mode=mode, speed_mm_s=self.speed_mm_s,
                             T_flange_cam=cal.T_flange_cam, max_points=self.max_points)

    def _add(self, prof, meta: dict, frame: Any, mode: str) -> np.ndarray:
        enc = meta.get("encoder_mm")
        if mode == "encoder" and self._last_enc is not None and enc is not None and float(enc) < self._last_enc - 1e-6:
            self._scan = None  # the pass restarted
            self._rows = []
        if self._scan is None or self._scan_mode != mode:
            self._scan = self._assembler(mode)
            self._scan_mode = mode
            self._rows = []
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

    def snapshot(self) -> dict | None:
        """What "Save scan" needs, copied under the lock: rows, a fresh assembler of the same
        settings, the calibration and the scan mode; None when nothing was scanned."""
        with self._lock:
            if self._scan is None or not self._rows or self._cal is None:
                return None
            return {"rows": list(self._rows), "assembler": self._assembler(self._scan_mode), "calibration": self._cal,
                    "mode": self._scan_mode}


def save_scan_session(snapshot: dict, folder: str | Path, source: str, calibrations: dict, catalog: Any,
                      method: str = "model", progress: Any = None) -> dict:
    """Worker: assemble (with repair) and write a scan session; returns a summary for the page."""
    from core.laser.live import assemble_scan, repair_geometry_for
    from core.progress import report

    write, analyse, why = scan_session_api()
    if write is None:
        from core.errors import InputError

        raise InputError(f"The scan cannot be saved: {why}.")
    cal = snapshot["calibration"]
    scan = assemble_scan(snapshot["rows"], snapshot["assembler"], dx_mm=SAVE_DX_MM, method=method,
                         geometry=repair_geometry_for(cal), progress=progress)
    report(progress, 0.85, "roughness report")
    frame = "base" if snapshot["mode"] == "robot" else "sensor"
    notes = (f"Measured with {cal.describe()}. {scan.n_profiles} profiles, {scan.n_lost} lost grid points, "
             f"{scan.n_repaired} repaired ({method}); scan from {snapshot['mode']}.")
    session = write(folder, scan.heightmap, points=scan.points, repaired=scan.repaired, source=source,
                    calibrations=calibrations, frame=frame, intensity=scan.intensity,
                    repaired_mask=scan.repaired_mask, catalog=catalog, analyse=analyse is not None, notes=notes)
    report(progress, 1.0, "saved")
    return {"folder": str(session.folder), "summary": session.summary, "points": int(len(scan.points)),
            "repaired": scan.n_repaired, "lost": scan.n_lost, "analysis_error": session.manifest.get("analysis_error"),
            "report": session.report is not None}


class ProfileModePage(QWidget):
    """The Profile inspect mode (see the module docstring)."""

    def __init__(self, context: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("profileMode")
        self.context = context
        from app.live.laser_processor import laser_pipeline

        self.pipeline = laser_pipeline(context)
        self.proc = ProfileProcessor(self.pipeline)
        self._saving = False
        self.last_saved: dict | None = None
        self._message_until = 0.0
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
        self._update_save_button()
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
        self.save_button = QPushButton("Save scan\u2026")
        self.save_button.clicked.connect(self._save_dialog)
        bl.addWidget(self.save_button)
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
        """The calibration is the shared pipeline's (camera, light-plane and hand-eye files, checked
        together; the simulator nominal on simulated laser scenes without files): follow it."""
        self.proc.calibration_changed()
        pipe = self.pipeline
        if pipe.files_profiler is not None:
            note = f"calibration: {pipe.files_profiler.calibration.label} with the saved camera calibration"
            if pipe.calibration_problem:
                note += f" ({pipe.calibration_problem})"
        elif pipe.calibration_problem:
            note = f"calibration problem: {pipe.calibration_problem}"
        else:
            note = ("No light-plane calibration: the stripe is shown; for 3-D profiles calibrate the camera and the "
                    "light plane (on the simulated cell the simulator nominal calibration - its exact camera and "
                    "light plane - is used).")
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

    # ------------------------------------------------------------------ save
    def _update_save_button(self) -> None:
        write, _analyse, why = scan_session_api()
        if write is None:
            self.save_button.setEnabled(False)
            self.save_button.setToolTip(f"Not available: {why}.")
            return
        has = self.proc.scan_info()[1] > 0
        self.save_button.setEnabled(has and not self._saving)
        self.save_button.setToolTip("Save the scan (points, repaired lost columns, height map, roughness report) as a "
                                    "scan session in the data folder; it is listed in Review"
                                    if has else "Nothing to save yet: scan a part first")

    def default_scan_folder(self) -> Path:
        from core.io.scan_session import new_scan_folder

        runner = getattr(self.context, "source_runner", None)
        name = (getattr(runner, "source_name", "") or getattr(self.context, "source_spec", "") or "scan")
        return new_scan_folder(self.context.data_dir, name.replace("sim:", "sim-").split("/")[-1])

    def _save_dialog(self) -> None:
        folder = self.default_scan_folder()
        folder.parent.mkdir(parents=True, exist_ok=True)
        path, _ = QFileDialog.getSaveFileName(self, "Save scan as a scan session (a new folder)", str(folder),
                                              "Scan session folder (*)")
        if path:
            self.save_scan(path)

    def save_scan(self, folder: str | Path, method: str = "model") -> bool:
        """Write the scan so far as a scan session in ``folder`` (worker); False if nothing to save."""
        from app.workers import run_task

        write, _analyse, why = scan_session_api()
        if write is None:
            self.status_label.setText(f"Cannot save: {why}.")
            self._message_until = time.monotonic() + 10.0
            return False
        snap = self.proc.snapshot()
        if snap is None:
            self.status_label.setText("Nothing to save yet: no profile was measured.")
            self._message_until = time.monotonic() + 10.0
            return False
        runner = getattr(self.context, "source_runner", None)
        source = (getattr(runner, "spec", "") if runner is not None else "") or getattr(self.context, "source_spec", "")
        cal = snap["calibration"]
        cals = {}
        if not cal.nominal:
            for kind in ("camera", "light_plane", "hand_eye"):
                p = self.context.calibration_path(kind)
                if p is not None and (kind != "hand_eye" or cal.T_flange_cam is not None):
                    cals[kind] = p
        catalog = Path(self.context.data_dir) / "catalog.sqlite"
        self._saving = True
        self.last_saved = None
        self._update_save_button()
        self.stats_label.setText(f"saving {len(snap['rows'])} profiles\u2026")
        run_task(self, save_scan_session, snap, str(folder), source, cals, catalog, method,
                 on_done=self._on_saved, on_error=self._on_save_error)
        return True

    def _on_saved(self, info: dict) -> None:
        self._saving = False
        self.last_saved = info
        extra = f"; report not written: {info['analysis_error']}" if info.get("analysis_error") else ""
        msg = (f"Saved scan session {info['folder']}: {info['points']} points, {info['repaired']} of {info['lost']} "
               f"lost points repaired; {info['summary']}{extra}")
        self.status_label.setText(msg)
        self.status_label.setStyleSheet("")
        self._message_until = time.monotonic() + 15.0
        if hasattr(self.context, "status_message"):
            self.context.status_message.emit(msg)
        self._update_save_button()

    def _on_save_error(self, exc: BaseException, tb: str = "") -> None:
        self._saving = False
        self.last_saved = {"error": str(exc)}
        self.status_label.setText(f"The scan was not saved: {exc}")
        self.status_label.setStyleSheet("color: #ff6b6b;")
        self._message_until = time.monotonic() + 30.0
        self._update_save_button()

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
        if not self._saving and time.monotonic() >= self._message_until:
            self.status_label.setText((err + "  " if err else "") + label)
            self.status_label.setStyleSheet("color: #ff6b6b;" if err else "")
        self._update_save_button()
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
