"""The live laser pipeline of the GUI: every frame of a laser source is measured once, in the
source's reader thread, and the result is written into the frame's metadata so that the Live,
Profile and Surface modes all show the same **measured** data.

    pipeline = laser_pipeline(context)      # one per AppContext (created on first use)
    lp = pipeline.process(frame)            # LiveProfile or None; idempotent per frame

Per processed frame (``core.laser.live.LiveProfiler``):

- ``meta["scan_points_mm"]``: (N, 3) measured points, mm, in the scan frame: the travel frame
  (sensor frame at encoder 0, shifted by ``encoder_mm``; the simulated cell's workpiece frame) or
  the robot base when the frame has ``T_base_flange`` and a hand-eye calibration is set;
- ``meta["profile"]``: per image column ``x_mm``, ``z_mm`` (sensor frame, z NaN where lost),
  ``intensity`` (raw DN), ``flags`` (1 saturated, 2 weak, 4 doubled, 8 lost), ``v_px``,
  ``frame`` ("sensor") and ``calibration`` (which calibration measured it);
- ``meta["laser"]``: ``{"calibration", "source" ("calibration files" | "simulator nominal"),
  "scan_frame", "lost_fraction"}``;
- ``meta["figures"]``: "Profile points", "Lost (%)", "Processing (ms)" (merged into any figures
  already there).

When it runs: registered with ``SourceRunner.add_processor`` while the active source is a laser
source - a simulated laser scene ("sim", "sim:cell", "sim:concave"), a replay of one, or a camera /
other replay when calibration files are set. Calibration: the context's "camera" and
"light_plane" files (checked to belong together) and optionally "hand_eye"; without them, frames
of a simulated laser scene use ``core.laser.live.nominal_calibration_for`` ("simulator nominal",
shown as such), and other frames are not measured (``status_text`` says why). The registration
and the calibration are re-evaluated on ``context.source_changed`` and
``context.calibration_changed``.

Modes that accumulate data in the reader thread call ``process(frame)`` first in their own
processor: the work is done once per frame whoever asks first (the processors' order does not
matter), and never on the GUI thread while a SourceRunner is there.
"""
from __future__ import annotations

import json
import logging
import threading
from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import QObject, Signal

from core.laser.live import (FILES_SOURCE, LASER_SCENES, NOMINAL_SOURCE, LaserCalibration, LiveProfile, LiveProfiler,
                             nominal_calibration_for)

log = logging.getLogger(__name__)

DEFAULT_SIM_SCENE = "cell"


def spec_laser_kind(spec: str) -> tuple[str, str]:
    """What a source spec is for the laser pipeline: ``(kind, scene)``.

    kind: "sim" (a simulated laser scene; scene = its name), "replay-sim" (a recording of one),
    "device" (a camera, or a recording of a camera: measured only with calibration files), or
    "other" (a simulated scene that is not a laser scene; scene = its name).
    """
    spec = spec or "sim"
    kind, _, arg = spec.partition(":")
    if kind == "sim":
        scene = arg or DEFAULT_SIM_SCENE
        return ("sim" if scene in LASER_SCENES else "other"), scene
    if kind == "replay":
        src = ""
        try:
            src = str(json.loads((Path(arg) / "manifest.json").read_text(encoding="utf-8")).get("source") or "")
        except (OSError, ValueError, AttributeError):
            pass
        if src.startswith("sim"):
            k, scene = spec_laser_kind(src)
            return ("replay-sim" if k == "sim" else "other"), scene
        return "device", ""
    return "device", ""


class LaserPipeline(QObject):
    """One per AppContext; see the module docstring. Lives on the GUI thread, ``process`` runs in
    whichever thread calls it (the reader thread with a SourceRunner)."""

    #: the calibration, the registration or the last problem changed (GUI thread)
    changed = Signal()

    def __init__(self, context: Any) -> None:
        super().__init__(context if isinstance(context, QObject) else None)
        self.context = context
        self._lock = threading.Lock()
        self._files: LiveProfiler | None = None      # from the calibration files
        self._nominal: dict[str, LiveProfiler] = {}  # per simulated scene
        self.calibration_problem = ""                # the files could not be used: why
        self.frame_problem = ""                      # the last frame could not be measured: why
        self._registered_with: Any = None
        self._last_frame: Any = None
        self._last_result: LiveProfile | None = None
        self.frames_processed = 0
        self.last_calibration = ""                   # describe() of the calibration that measured the last frame
        self.last_source = ""                        # its source: "calibration files" or "simulator nominal"
        self.source_problem = ""                     # the active source is not measured: why
        self.last_laser_calibration: LaserCalibration | None = None
        self.resolve_calibration()
        if hasattr(context, "calibration_changed"):
            context.calibration_changed.connect(self._on_calibration_changed)
        if hasattr(context, "source_changed"):
            context.source_changed.connect(lambda _spec: self.update_registration())
        self.update_registration()

    # ------------------------------------------------------------------ calibration (GUI thread)
    def _on_calibration_changed(self, kind: str) -> None:
        if kind in ("camera", "light_plane", "hand_eye"):
            self.resolve_calibration()
            self.update_registration()

    def resolve_calibration(self) -> None:
        """Load the camera, light-plane and (optional) hand-eye files of the context."""
        from core.errors import WeldscopeError

        ctx = self.context
        profiler, problem = None, ""
        try:
            cam = ctx.load_camera() if hasattr(ctx, "load_camera") else None
            lp_path = ctx.calibration_path("light_plane") if hasattr(ctx, "calibration_path") else None
            if cam is not None and lp_path is not None:
                from core.laser.plane_file import load_light_plane

                plane = load_light_plane(lp_path, camera=cam).plane
                cam_path = ctx.calibration_path("camera")
                T_fc, he_name = None, ""
                he = ctx.calibration_path("hand_eye")
                if he is not None:
                    try:
                        from core.calib.hand_eye_file import load_hand_eye

                        hec = load_hand_eye(he)
                        hec.check_camera(cam)
                        T_fc, he_name = hec.T_flange_cam, he.name
                    except WeldscopeError as exc:   # robot-base scans stay unavailable, the rest works
                        problem = f"hand-eye not used: {exc}"
                label = " + ".join(n for n in (cam_path.name if cam_path else "camera", lp_path.name, he_name) if n)
                profiler = LiveProfiler(LaserCalibration(cam, plane, T_fc, FILES_SOURCE, label))
            elif lp_path is not None and cam is None:
                problem = "a light-plane calibration is set but no camera calibration: calibrate the camera first."
        except WeldscopeError as exc:
            profiler, problem = None, f"the saved calibration cannot be used: {exc}"
        except (OSError, ValueError, KeyError, TypeError) as exc:
            profiler, problem = None, f"the saved calibration cannot be read ({exc}); save it again in Calibrate."
        with self._lock:
            self._files = profiler
            self.calibration_problem = problem
            self._last_frame, self._last_result = None, None
        self.changed.emit()

    @property
    def files_profiler(self) -> LiveProfiler | None:
        return self._files

    def profiler_for(self, frame: Any) -> LiveProfiler | None:
        """The profiler that measures ``frame``: the calibration files, else the simulator nominal
        for frames of a simulated laser scene, else None."""
        meta = getattr(frame, "meta", None) or {}
        scene = meta.get("scene")
        if isinstance(scene, str) and scene and scene not in LASER_SCENES:
            return None        # a simulated scene that is not a laser-line image (stereo, pool, ...)
        with self._lock:
            if self._files is not None:
                return self._files
            if scene in LASER_SCENES:
                if scene not in self._nominal:
                    cal = nominal_calibration_for(scene)
                    self._nominal[scene] = LiveProfiler(cal) if cal is not None else None
                return self._nominal[scene]
        return None

    # ------------------------------------------------------------------ registration (GUI thread)
    def _runner(self) -> Any:
        r = getattr(self.context, "source_runner", None)
        return r if r is not None and hasattr(r, "add_processor") else None

    def wants_source(self, spec: str) -> tuple[bool, str]:
        """(register?, why not) for a source spec."""
        kind, scene = spec_laser_kind(spec)
        if kind in ("sim", "replay-sim"):
            return True, ""
        if kind == "other":
            return False, f"the simulated scene '{scene}' is not a laser-line scene"
        if self._files is not None:
            return True, ""
        return False, ("no laser calibration: calibrate the camera and the light plane (Calibrate) to measure "
                       "profiles from this source")

    def update_registration(self) -> None:
        """Register ``process`` with the SourceRunner when the active source is a laser source."""
        runner = self._runner()
        if runner is None:
            return
        spec = getattr(runner, "spec", "") or getattr(self.context, "source_spec", "") or "sim"
        want, why = self.wants_source(spec)
        if want:
            runner.add_processor(self.process)
            self._registered_with = runner
        else:
            runner.remove_processor(self.process)
            self._registered_with = None
        self.source_problem = why
        self.changed.emit()

    @property
    def registered(self) -> bool:
        return self._registered_with is not None

    def detach(self) -> None:
        runner = self._registered_with
        if runner is not None:
            runner.remove_processor(self.process)
        self._registered_with = None

    # ------------------------------------------------------------------ per frame (any thread)
    def process(self, frame: Any) -> LiveProfile | None:
        """Measure ``frame`` (once; a second call with the same frame returns the same result) and
        write the metadata keys of the module docstring. None when the frame is not measured."""
        if frame is None:
            return None
        with self._lock:
            if frame is self._last_frame:
                return self._last_result
        profiler = self.profiler_for(frame)
        result = None
        if profiler is not None and getattr(frame, "image", None) is not None:
            meta = frame.meta if frame.meta is not None else {}
            problem = profiler.check_image(frame.image)
            if problem:
                self.frame_problem = problem[0].lower() + problem[1:]
            else:
                enc = meta.get("encoder_mm")
                enc = float(enc) if isinstance(enc, (int, float)) and np.isfinite(enc) else None
                from core.errors import WeldscopeError

                try:
                    result = profiler.process(frame.image, encoder_mm=enc, T_base_flange=meta.get("T_base_flange"),
                                              index=getattr(frame, "index", None))
                except (WeldscopeError, ValueError) as exc:     # e.g. an image too small for the detector
                    self.frame_problem = str(exc)
                    result = None
                if result is not None:
                    self._annotate(frame, result, profiler)
                    self.frame_problem = ""
                    self.frames_processed += 1
                    self.last_calibration = result.calibration
                    self.last_source = profiler.calibration.source
                    self.last_laser_calibration = profiler.calibration
        with self._lock:
            self._last_frame, self._last_result = frame, result
        return result

    __call__ = process

    @staticmethod
    def _annotate(frame: Any, lp: LiveProfile, profiler: LiveProfiler) -> None:
        meta = frame.meta
        if meta is None:
            meta = frame.meta = {}
        meta["scan_points_mm"] = np.round(lp.points_scan, 4)
        meta["profile"] = lp.meta_profile()
        meta["laser"] = {"calibration": lp.calibration, "source": profiler.calibration.source,
                         "scan_frame": lp.scan_frame, "lost_fraction": round(lp.lost_fraction, 4)}
        figs = dict(meta.get("figures") or {})
        figs.update(lp.figures())
        meta["figures"] = figs

    # ------------------------------------------------------------------ for the pages (GUI thread)
    def status_text(self) -> str:
        """One line for the pages: "calibration: ..." (what measures the frames) or "not measured: why"."""
        if self.frame_problem:
            return f"not measured: {self.frame_problem}"
        if self._files is not None:
            text = f"calibration: {self._files.calibration.describe()}"
        else:
            runner = self._runner()
            spec = (getattr(runner, "spec", "") if runner is not None else "") or getattr(self.context, "source_spec", "")
            kind, _scene = spec_laser_kind(spec)
            if self.last_source == NOMINAL_SOURCE or kind in ("sim", "replay-sim"):
                text = (f"calibration: {NOMINAL_SOURCE} (the simulator's exact camera and light plane; "
                        "no calibration files)")
            else:
                text = "not measured: " + (self.source_problem or "no laser calibration: calibrate the camera and "
                                           "the light plane")
        if self.calibration_problem:
            text += f"  ({self.calibration_problem})"
        return text


def laser_pipeline(context: Any) -> LaserPipeline:
    """The context's laser pipeline (created on first use, lives as long as the context)."""
    p = getattr(context, "_laser_pipeline", None)
    if p is None:
        p = LaserPipeline(context)
        context._laser_pipeline = p
    return p
