"""Frame sources: the simulated cell, a replayed recording, a real camera.

All yield ``core.frame.Frame`` so everything downstream works with any of them.
``open_source(spec)`` builds one from a text spec:

    "sim"              the default simulated scene ("cell")
    "sim:SCENE"        a named simulated scene (see core.sim.scenes.available_scenes())
    "replay:DIR"       a recording folder (core.io.recording)
    "camera:N"         OpenCV VideoCapture device N; "camera:URL" for a stream URL
"""
from __future__ import annotations

import threading
import time
from typing import Any, Iterator

import numpy as np

from core.errors import InputError
from core.frame import Frame

DEFAULT_SCENE = "cell"


class _SourceBase:
    name: str = "source"
    nominal_fps: float = 0.0

    def read(self) -> Frame | None:  # pragma: no cover - abstract
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __iter__(self) -> Iterator[Frame]:
        while True:
            f = self.read()
            if f is None:
                return
            yield f

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Pacer:
    """Sleeps so that frames come out at their timestamps (realtime sources)."""

    def __init__(self) -> None:
        self._t0: float | None = None
        self._t_first = 0.0

    def reset(self) -> None:
        self._t0 = None

    def wait_for(self, t_s: float) -> None:
        now = time.monotonic()
        if self._t0 is None:
            self._t0, self._t_first = now, t_s
            return
        delay = (self._t0 + (t_s - self._t_first)) - now
        if delay > 0:
            time.sleep(delay)
        elif delay < -0.5:  # fell far behind (slow consumer): re-anchor instead of bursting
            self._t0, self._t_first = now, t_s


class SimulatedSource(_SourceBase):
    """Frames rendered by a simulated scene, with ground truth in ``frame.meta['truth']``.

    Args:
        scene: scene name (or a scene object with ``render(i)``).
        realtime: sleep to keep the scene's frame rate (GUI); False = as fast as rendering goes.
        fps: override of the scene's nominal frame rate.
        seed: random seed of the scene.
        frames: stop after this many frames (None = the scene's own length, or endless).
        loop: restart at frame 0 when a finite scene ends (the live demo).
    """

    def __init__(self, scene: Any = DEFAULT_SCENE, realtime: bool = True, fps: float | None = None,
                 seed: int = 0, frames: int | None = None, loop: bool = False, **scene_options: Any) -> None:
        from core.sim.scenes import make_scene

        self.scene = make_scene(scene, seed=seed, **scene_options) if isinstance(scene, str) else scene
        self.name = f"sim:{getattr(self.scene, 'name', scene)}"
        self.nominal_fps = float(fps or getattr(self.scene, "nominal_fps", 25.0))
        self.realtime = realtime
        self.frames = frames
        self.loop = loop
        self._i = 0
        self._pacer = _Pacer()
        self._len = getattr(self.scene, "n_frames", None)

    def read(self) -> Frame | None:
        if self.frames is not None and self._i >= self.frames:
            return None
        k = self._i
        if self._len is not None and k >= self._len:
            if not self.loop:
                return None
            k = k % self._len
        t_s = self._i / self.nominal_fps
        if self.realtime:
            self._pacer.wait_for(t_s)
        frame = self.scene.render(k)
        frame.index, frame.t_s = self._i, t_s
        frame.meta.setdefault("source", self.name)
        self._i += 1
        return frame


class ReplaySource(_SourceBase):
    """Frames of a recording, at the recorded rate (``realtime``) or as fast as possible.

    ``pause()``, ``resume()``, ``step()`` (one frame while paused), ``seek(i)`` are thread-safe;
    a paused ``read()`` blocks until resumed or stepped (polling every 50 ms, so a reader thread
    can still be stopped: ``close()`` ends a blocked read with None).
    """

    def __init__(self, folder: str, realtime: bool = True, loop: bool = False) -> None:
        from core.io.recording import open_recording

        self.recording = open_recording(folder)
        if len(self.recording) == 0:
            raise InputError(f"Recording {folder} holds no complete frame.")
        self.warnings = list(self.recording.warnings)
        self.name = f"replay:{folder}"
        dur = self.recording.duration_s
        self.nominal_fps = (len(self.recording) - 1) / dur if dur > 0 else 25.0
        self.realtime = realtime
        self.loop = loop
        self._i = 0
        self._paused = False
        self._steps = 0
        self._closed = False
        self._lock = threading.Lock()
        self._pacer = _Pacer()

    def __len__(self) -> int:
        return len(self.recording)

    @property
    def position(self) -> int:
        return self._i

    def pause(self) -> None:
        self._paused = True

    def resume(self) -> None:
        self._paused = False
        self._pacer.reset()

    def step(self) -> None:
        with self._lock:
            self._steps += 1

    def seek(self, index: int) -> None:
        with self._lock:
            self._i = int(np.clip(index, 0, len(self.recording) - 1))
        self._pacer.reset()

    def read(self) -> Frame | None:
        while self._paused and not self._closed:
            with self._lock:
                if self._steps > 0:
                    self._steps -= 1
                    break
            time.sleep(0.05)
        if self._closed:
            return None
        with self._lock:
            if self._i >= len(self.recording):
                if not self.loop:
                    return None
                self._i = 0
                self._pacer.reset()
            i = self._i
            self._i += 1
        frame = self.recording.frame(i)
        if self.realtime and not self._paused:
            self._pacer.wait_for(frame.t_s)
        frame.meta.setdefault("source", self.name)
        return frame

    def close(self) -> None:
        self._closed = True


class CameraSource(_SourceBase):
    """A camera through OpenCV VideoCapture (device index or stream URL)."""

    def __init__(self, device: int | str = 0) -> None:
        import cv2

        self.device = device
        self._cap = cv2.VideoCapture(device)
        if not self._cap.isOpened():
            self._cap.release()
            what = f"index {device}" if isinstance(device, int) else f"'{device}'"
            raise InputError(f"No camera at {what}. Check that it is plugged in and not used by another program, "
                             "or choose 'Simulated cell' or 'Replay folder' as the source.")
        fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.nominal_fps = float(fps) if fps and fps > 0 else 30.0
        self.name = f"camera:{device}"
        self._t0 = time.monotonic()
        self._i = 0

    def read(self) -> Frame | None:
        ok, img = self._cap.read()
        if not ok or img is None:
            return None
        f = Frame(self._i, time.monotonic() - self._t0, img, meta={"source": self.name})
        self._i += 1
        return f

    def close(self) -> None:
        self._cap.release()


def open_source(spec: str = "sim", **options: Any):
    """Build a source from a text spec ("sim", "sim:SCENE", "replay:DIR", "camera:N|URL")."""
    spec = (spec or "sim").strip()
    kind, _, arg = spec.partition(":")
    if kind == "sim":
        return SimulatedSource(arg or DEFAULT_SCENE, **options)
    if kind == "replay":
        if not arg:
            raise InputError("replay needs a folder: replay:DIR")
        return ReplaySource(arg, **options)
    if kind == "camera":
        dev: int | str = int(arg) if arg.isdigit() else (arg or 0)
        return CameraSource(dev)
    raise InputError(f"Unknown source '{spec}'. Use sim, sim:SCENE, replay:DIR or camera:N.")
