"""AppContext: the state the GUI's pages share (settings, calibrations, the live source).

Pages receive the context in their factory and use:
- ``calibration_path(kind)`` / ``set_calibration(kind, path)``: the current calibration file of
  each kind ("camera", "light_plane", "hand_eye", "preset_stereo", ...). Setting one marks the
  step done and the steps that depend on it stale.
- ``step_state(kind, depends_on)``: "not done", "done" or "stale".
- ``load_camera()``: the current camera calibration as a CameraModel, or None.
- ``frame_arrived`` signal: the latest Frame of the active source, on the GUI thread. Views
  that are busy drop frames rather than queue them.
- ``request_source(spec)``: switch the active source ("sim:SCENE", "replay:DIR", "camera:N").
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from PySide6.QtCore import QObject, Signal

from app.settings import Settings, data_dir


class AppContext(QObject):
    calibration_changed = Signal(str)
    frame_arrived = Signal(object)
    source_changed = Signal(str)
    source_error = Signal(str)
    status_message = Signal(str)
    #: (state, text) of the offset link for the status bar; state is "ok", "warn", "error" or "off".
    link_state_changed = Signal(str, str)
    link_state: tuple[str, str] = ("off", "")

    def __init__(self, settings: Settings | None = None, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.settings = settings or Settings()
        self.source_spec: str = self.settings.get("source", "sim")
        self._source_runner: Any = None  # set by the main window (app.source_runner.SourceRunner)

    # ------------------------------------------------------------- calibrations
    @property
    def data_dir(self) -> Path:
        return data_dir()

    def calibration_path(self, kind: str) -> Path | None:
        entry = self.settings.get("calibrations", {}).get(kind)
        if not entry:
            return None
        p = Path(entry["path"])
        return p if p.exists() else None

    def calibration_time(self, kind: str) -> float | None:
        entry = self.settings.get("calibrations", {}).get(kind)
        return float(entry["saved_at"]) if entry and self.calibration_path(kind) else None

    def set_calibration(self, kind: str, path: str | Path) -> None:
        cals = dict(self.settings.get("calibrations", {}))
        cals[kind] = {"path": str(Path(path).resolve()), "saved_at": time.time()}
        self.settings.set("calibrations", cals)
        self.settings.save()
        self.calibration_changed.emit(kind)

    def step_state(self, kind: str, depends_on: tuple[str, ...] = ()) -> str:
        t = self.calibration_time(kind)
        if t is None:
            return "not done"
        for dep in depends_on:
            td = self.calibration_time(dep)
            if td is None or td > t:
                return "stale"
        return "done"

    def load_json(self, kind: str) -> dict | None:
        p = self.calibration_path(kind)
        return json.loads(p.read_text(encoding="utf-8")) if p else None

    def load_camera(self):
        """The current camera calibration as a core.camera.CameraModel, or None when none is set.

        The file gets the checks of ``core.calib.camera_file.load_camera_calibration`` (schema
        version, kind, camera matrix, distortion, image size). A damaged or incompatible file
        raises that InputError / CompatibilityError (a message naming the file and what to do),
        after showing it in the main window's status bar (``status_message``); the image-size
        check against a live image is the caller's (``CameraModel.check_size``)."""
        from core.calib.camera_file import load_camera_calibration
        from core.errors import WeldscopeError

        path = self.calibration_path("camera")
        if path is None:
            return None
        try:
            return load_camera_calibration(path).camera
        except WeldscopeError as exc:
            self.status_message.emit(f"Camera calibration not usable: {exc}")
            raise

    # ------------------------------------------------------------- source
    def request_source(self, spec: str) -> None:
        """Switch the active source: "sim" (default scene), "sim:SCENE", "replay:DIR", "camera:N"."""
        self.source_spec = spec
        if not spec.startswith("sim:"):
            self.settings.set("source", spec)
        if self._source_runner is not None:
            self._source_runner.open(spec)
        self.source_changed.emit(spec)

    # ------------------------------------------------------------- status (added by the GUI shell)
    @property
    def source_runner(self) -> Any:
        """The main window's app.source_runner.SourceRunner (None without a main window)."""
        return self._source_runner

    def set_link_state(self, state: str, text: str = "") -> None:
        """Show the offset link's state in the status bar: "ok" (green), "warn" (amber),
        "error" (red) or "off" (grey), with ``text`` such as "Link /dev/ttyUSB0 115200 - 2 ms"."""
        self.link_state = (state, text)
        self.link_state_changed.emit(state, text)
