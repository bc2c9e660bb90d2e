"""SourceRunner: reads the active frame source in a worker thread and hands the newest frame
to the GUI; also the Recorder sink (Record / Stop).

    runner = SourceRunner(context)          # sets context._source_runner = runner
    runner.open("sim")                      # or context.request_source("replay:/path")
    runner.start_recording()                # frames go to <data_dir>/recordings/<time>_<source>
    runner.stop_recording()
    runner.shutdown()                       # bounded: every reader thread asked to stop and awaited

Threads: one ``_ReaderThread`` per opened source. It opens the source (a camera can take
seconds), calls ``read()`` in a loop, measures the source frame rate, writes frames to the
active ``RecordingWriter`` (the recorder lives in that thread, never in the GUI thread) and
stores only the **newest** frame in a one-slot mailbox. The GUI thread is woken by a queued
signal only when the mailbox was empty, so a slow GUI drops frames instead of queueing them
(``frames_dropped``). Switching source never blocks the GUI: the old thread is asked to stop
and retired; its late frames are ignored. ``shutdown`` (window close) waits with a timeout.

Figures exposed for the status bar: ``fps`` (source frames per second, measured over the last
~2 s), ``latency_s`` (capture -> all ``frame_arrived`` handlers done on the GUI thread),
``frames_read``, ``frames_shown``, ``frames_dropped``, ``recorded_frames``, ``state``.
"""
from __future__ import annotations

import logging
import re
import threading
import time
import traceback
from collections import deque
from datetime import datetime
from pathlib import Path
from typing import Any

from PySide6.QtCore import QObject, QThread, Signal, Slot

from core.errors import WeldscopeError


#: Frame.meta keys written by live pipelines (app/live), not by the source: not recorded.
DERIVED_META_KEYS = ("scan_points_mm", "profile", "laser")

log = logging.getLogger(__name__)

#: Every reader thread that may still run, whoever owns it: a QThread object destroyed while its
#: thread runs aborts the process, so references are kept here until the thread has finished.
_LIVE_READERS: set["_ReaderThread"] = set()

#: Extra options per source kind for the live GUI (the simulated cell loops forever).
GUI_SOURCE_OPTIONS: dict[str, dict[str, Any]] = {"sim": {"loop": True}, "replay": {}, "camera": {}}

#: Runner options (not passed to the source) per kind: a replay holds at its last frame (paused,
#: seekable) instead of ending, like a video player.
GUI_RUNNER_OPTIONS: dict[str, dict[str, Any]] = {"replay": {"hold_at_end": True}}


def technician_message(exc: BaseException, spec: str) -> str:
    """A message a technician can act on for a failure of source ``spec``."""
    if isinstance(exc, WeldscopeError):
        return str(exc)
    if isinstance(exc, MemoryError):
        return f"Out of memory while reading '{spec}'. Close other programs or choose a smaller source."
    if isinstance(exc, OSError):
        return f"Could not read '{spec}': {exc.strerror or exc}. Check the file or device and try again."
    return (f"The source '{spec}' stopped because of an internal error ({type(exc).__name__}: {exc}). "
            "Choose the source again; if it happens again, report it with the log.")


def default_recording_folder(data_dir: Path, source_name: str) -> Path:
    """``<data_dir>/recordings/<YYYYmmdd-HHMMSS>_<source>`` (a new, unused folder)."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "-", source_name.split("/")[-1] if "/" in source_name else source_name)
    safe = safe.strip("-")[:40] or "source"
    base = data_dir / "recordings" / f"{datetime.now():%Y%m%d-%H%M%S}_{safe}"
    folder, k = base, 1
    while folder.exists():
        k += 1
        folder = base.with_name(f"{base.name}_{k}")
    return folder


class _ReaderThread(QThread):
    """Opens one source and reads it until asked to stop. Touches no widget."""

    opened = Signal(int, str, float)         # generation, source name, nominal fps
    frame_ready = Signal(int)                # generation (mailbox was empty)
    failed = Signal(int, str)                # generation, technician message
    ended = Signal(int)                      # generation (end of stream)
    recording_started = Signal(int, str)     # generation, folder
    recording_stopped = Signal(int, str, int, str)  # generation, folder, frames, error ("" if fine)

    def __init__(self, generation: int, spec: str, options: dict[str, Any], catalog_path: Path | None,
                 hold_at_end: bool = False, processors: Any = None) -> None:
        super().__init__()
        self.hold_at_end = hold_at_end
        self._processors = processors or (lambda: ())
        self._failed_processors: set[int] = set()
        self.generation = generation
        self.spec = spec
        self.options = options
        self.catalog_path = catalog_path
        self.source: Any = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._mailbox: tuple[Any, float] | None = None
        self._times: deque[float] = deque(maxlen=60)
        self.frames_read = 0
        # recorder state (requests from the GUI thread, handled in this thread)
        self._rec_request: tuple[Path, dict] | None = None
        self._rec_stop = False
        self._writer: Any = None
        self.recorded = 0

    # ---------------------------------------------------------------- GUI-thread API
    def request_stop(self) -> None:
        self._stop.set()
        src = self.source
        # ReplaySource.close() only sets a flag that ends a paused read; safe from any thread.
        if src is not None and type(src).__name__ == "ReplaySource":
            try:
                src.close()
            except Exception:  # noqa: BLE001
                pass

    def take(self) -> tuple[Any, float] | None:
        with self._lock:
            item, self._mailbox = self._mailbox, None
        return item

    def fps(self) -> float:
        with self._lock:
            t = list(self._times)
        if len(t) < 2:
            return 0.0
        now = time.monotonic()
        recent = [x for x in t if now - x <= 2.5] or t[-2:]
        if len(recent) < 2:
            # one frame in the window: the rate is at most 1 / age of the previous one
            return 1.0 / max(now - t[-2], 1e-6) if now - t[-1] < 5 else 0.0
        return (len(recent) - 1) / max(recent[-1] - recent[0], 1e-6)

    def start_recording(self, folder: Path, settings: dict) -> None:
        with self._lock:
            self._rec_request = (folder, settings)
            self._rec_stop = False

    def stop_recording(self) -> None:
        with self._lock:
            self._rec_stop = True
            self._rec_request = None

    @property
    def recording(self) -> bool:
        return self._writer is not None or self._rec_request is not None

    # ---------------------------------------------------------------- worker thread
    def run(self) -> None:  # noqa: C901 - one loop, several exits
        from core.sources import open_source

        try:
            self.source = open_source(self.spec, **self.options)
        except BaseException as exc:  # noqa: BLE001 - goes back to the GUI
            log.info("opening %s failed: %s", self.spec, traceback.format_exc())
            self.failed.emit(self.generation, technician_message(exc, self.spec))
            return
        if self._stop.is_set():
            self._close_source()
            return
        self.opened.emit(self.generation, str(self.source.name), float(self.source.nominal_fps or 0.0))
        try:
            while not self._stop.is_set():
                self._service_recorder()
                frame = self.source.read()
                if self._stop.is_set():
                    break
                if frame is None:
                    self.ended.emit(self.generation)
                    if self.hold_at_end and self._hold():
                        continue           # paused on the last frame; seek / step / resume go on
                    break
                t = time.monotonic()
                self.frames_read += 1
                self._process(frame)
                with self._lock:
                    self._times.append(t)
                    was_empty = self._mailbox is None
                    self._mailbox = (frame, t)
                if was_empty:
                    self.frame_ready.emit(self.generation)
                self._record(frame)
        except BaseException as exc:  # noqa: BLE001
            log.info("reading %s failed: %s", self.spec, traceback.format_exc())
            self.failed.emit(self.generation, technician_message(exc, self.spec))
        finally:
            self._close_writer()
            self._close_source()

    def _process(self, frame: Any) -> None:
        """Run the registered per-frame processors (every frame, in this thread)."""
        for fn in self._processors():
            try:
                fn(frame)
            except Exception:  # noqa: BLE001 - a broken processor must not stop the source
                if id(fn) not in self._failed_processors:
                    self._failed_processors.add(id(fn))
                    log.error("frame processor %r failed: %s", fn, traceback.format_exc())

    def _hold(self) -> bool:
        """At the end of a seekable source: pause on its last frame. False if not seekable."""
        src = self.source
        if not all(hasattr(src, a) for a in ("pause", "seek", "__len__")):
            return False
        src.pause()
        src.seek(len(src) - 1)
        return True

    def _service_recorder(self) -> None:
        with self._lock:
            req, stop = self._rec_request, self._rec_stop
            self._rec_request, self._rec_stop = None, False
        if stop:
            self._close_writer()
        if req is not None:
            self._close_writer()
            folder, settings = req
            try:
                from core.io.recording import RecordingWriter

                # results the live pipelines derive from the image are recomputed on replay
                self._writer = RecordingWriter(folder, str(self.source.name), settings,
                                               exclude_meta=DERIVED_META_KEYS)
                self.recorded = 0
                self.recording_started.emit(self.generation, str(folder))
            except BaseException as exc:  # noqa: BLE001
                self._writer = None
                self.recording_stopped.emit(self.generation, str(folder), 0,
                                            f"Could not start recording in {folder}: {technician_message(exc, self.spec)}")

    def _record(self, frame: Any) -> None:
        if self._writer is None:
            return
        try:
            self._writer.append(frame)
            self.recorded += 1
        except BaseException as exc:  # noqa: BLE001 - e.g. disk full: stop recording, keep the frames
            folder = str(self._writer.folder)
            try:
                self._writer.close()
            except BaseException:  # noqa: BLE001
                pass
            self._writer = None
            self.recording_stopped.emit(self.generation, folder, self.recorded,
                                        f"Recording stopped after {self.recorded} frames: {technician_message(exc, self.spec)}")

    def _close_writer(self) -> None:
        w, self._writer = self._writer, None
        if w is None:
            return
        error = ""
        try:
            w.close()
        except BaseException as exc:  # noqa: BLE001
            error = f"The recording {w.folder} could not be closed cleanly: {technician_message(exc, self.spec)}"
        if self.catalog_path is not None and w.count > 0:
            try:
                from core.io.catalog import Catalog
                from core.io.recording import describe

                info = describe(w.folder)
                Catalog(self.catalog_path).add("recording", w.folder, created=info.get("created"),
                                               summary={k: info.get(k) for k in
                                                        ("source", "frames", "fps", "duration_s", "image", "warnings")})
            except BaseException as exc:  # noqa: BLE001 - the recording itself is fine
                log.warning("could not index %s in the catalog: %s", w.folder, exc)
        self.recording_stopped.emit(self.generation, str(w.folder), int(w.count), error)

    def _close_source(self) -> None:
        src, self.source = self.source, None
        if src is not None:
            try:
                src.close()
            except Exception:  # noqa: BLE001
                log.info("closing %s: %s", self.spec, traceback.format_exc())


def _reap_finished() -> None:
    for t in list(_LIVE_READERS):
        if t.isFinished():
            _LIVE_READERS.discard(t)


def live_reader_threads() -> int:
    """Reader threads of any runner still running."""
    _reap_finished()
    return sum(1 for t in _LIVE_READERS if t.isRunning())


def stop_all_readers(timeout_ms: int = 3000) -> bool:
    """Ask every reader thread to stop and wait (``timeout_ms`` in total); True if all ended.
    For shutdown paths and test teardown."""
    deadline = time.monotonic() + timeout_ms / 1000.0
    threads = list(_LIVE_READERS)
    for t in threads:
        t.stop_recording()
        t.request_stop()
    ok = True
    for t in threads:
        ok &= t.wait(max(0, int((deadline - time.monotonic()) * 1000)))
    _reap_finished()
    return ok


class SourceRunner(QObject):
    """Owns the reader thread of the active source; lives on the GUI thread."""

    opened = Signal(str, float)              # source name, nominal fps
    state_changed = Signal(str)              # "idle", "opening", "running", "ended", "error"
    recording_changed = Signal(bool, str)    # recording?, folder
    recording_finished = Signal(str, int, str)  # folder, frames, error ("" when fine)

    def __init__(self, context: Any, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.context = context
        context._source_runner = self
        self._generation = 0
        self._thread: _ReaderThread | None = None
        self._retiring: list[_ReaderThread] = []
        self.spec: str = ""
        self.source_name: str = ""
        self.nominal_fps: float = 0.0
        self.state = "idle"
        self.error: str = ""
        self.latency_s: float | None = None
        self.frames_shown = 0
        self.recording_folder: str = ""
        self.last_frame: Any = None
        self._processors: tuple = ()

    # ---------------------------------------------------------------- control
    def open(self, spec: str, **options: Any) -> None:
        """Switch to source ``spec`` (returns at once; frames follow on ``frame_arrived``)."""
        self._retire_current()
        self._generation += 1
        kind = (spec or "sim").partition(":")[0]
        opts = dict(GUI_SOURCE_OPTIONS.get(kind, {}))
        opts.update(options)
        run_opts = dict(GUI_RUNNER_OPTIONS.get(kind, {}))
        if opts.get("loop"):
            run_opts["hold_at_end"] = False
        self.spec, self.source_name, self.nominal_fps = spec, "", 0.0
        self.error, self.latency_s, self.frames_shown, self.last_frame = "", None, 0, None
        catalog = Path(self.context.data_dir) / "catalog.sqlite"
        gen = self._generation
        t = _ReaderThread(gen, spec, opts, catalog, **run_opts,
                          processors=lambda: self._processors if gen == self._generation else ())
        t.opened.connect(self._on_opened)
        t.frame_ready.connect(self._on_frame_ready)
        t.failed.connect(self._on_failed)
        t.ended.connect(self._on_ended)
        t.recording_started.connect(self._on_recording_started)
        t.recording_stopped.connect(self._on_recording_stopped)
        self._thread = t
        self._set_state("opening")
        _LIVE_READERS.add(t)
        t.start()

    def close_source(self) -> None:
        """Stop reading (no source active afterwards)."""
        self._retire_current()
        self._generation += 1
        self.spec, self.source_name = "", ""
        self._set_state("idle")

    def _retire_current(self) -> None:
        t, self._thread = self._thread, None
        if t is None:
            return
        if t.recording:
            t.stop_recording()
        t.request_stop()
        if t.isRunning():
            self._retiring.append(t)
            t.finished.connect(self._reap)

    @Slot()
    def _reap(self) -> None:
        self._retiring = [t for t in self._retiring if not t.isFinished()]
        _reap_finished()

    def shutdown(self, timeout_ms: int = 3000) -> bool:
        """Stop every reader thread, waiting at most ``timeout_ms`` in total. True if all ended."""
        self._retire_current()
        self._generation += 1
        deadline = time.monotonic() + timeout_ms / 1000.0
        ok = True
        for t in list(self._retiring):
            t.request_stop()
        for t in list(self._retiring):
            left = max(0, int((deadline - time.monotonic()) * 1000))
            ok &= t.wait(left)
        self._reap()
        self._set_state("idle")
        return ok

    def live_threads(self) -> int:
        """Reader threads still running (the current one and retiring ones)."""
        ts = list(self._retiring) + ([self._thread] if self._thread is not None else [])
        return sum(1 for t in ts if t.isRunning())

    # ---------------------------------------------------------------- per-frame processors
    def add_processor(self, fn: Any) -> None:
        """Call ``fn(frame)`` in the reader thread for **every** frame (also those the GUI drops),
        e.g. to accumulate a scan. It must be quick, thread-safe and touch no widget; exceptions
        are logged once and ignored."""
        if fn not in self._processors:
            self._processors = self._processors + (fn,)

    def remove_processor(self, fn: Any) -> None:
        self._processors = tuple(f for f in self._processors if f is not fn and f != fn)

    # ---------------------------------------------------------------- figures
    @property
    def fps(self) -> float:
        return self._thread.fps() if self._thread is not None and self.state == "running" else 0.0

    @property
    def frames_read(self) -> int:
        return self._thread.frames_read if self._thread is not None else 0

    @property
    def frames_dropped(self) -> int:
        return max(0, self.frames_read - self.frames_shown)

    @property
    def recording(self) -> bool:
        return self._thread is not None and self._thread.recording

    @property
    def recorded_frames(self) -> int:
        return self._thread.recorded if self._thread is not None else 0

    @property
    def source(self) -> Any:
        """The live source object (e.g. a ReplaySource for pause/step/seek), or None.

        Only its thread-safe controls may be called from the GUI thread."""
        return self._thread.source if self._thread is not None else None

    # ---------------------------------------------------------------- recorder
    def start_recording(self, folder: str | Path | None = None) -> Path:
        """Record the active source's frames into ``folder`` (default: a new folder under
        ``<data_dir>/recordings``). Returns the folder; ``recording_changed`` follows."""
        from core.errors import InputError

        if self._thread is None or self.state not in ("opening", "running"):
            raise InputError("Nothing to record: choose a source first (Simulated cell, Replay or Camera).")
        name = self.source_name or self.spec or "source"
        folder = Path(folder) if folder else default_recording_folder(Path(self.context.data_dir), name)
        settings = {"spec": self.spec, "nominal_fps": self.nominal_fps}
        self._thread.start_recording(folder, settings)
        self.recording_folder = str(folder)
        return folder

    def stop_recording(self) -> None:
        if self._thread is not None:
            self._thread.stop_recording()

    # ---------------------------------------------------------------- slots (GUI thread)
    def _current(self, generation: int) -> bool:
        return generation == self._generation and self._thread is not None

    def _set_state(self, state: str) -> None:
        if state != self.state:
            self.state = state
            self.state_changed.emit(state)

    @Slot(int, str, float)
    def _on_opened(self, generation: int, name: str, fps: float) -> None:
        if not self._current(generation):
            return
        self.source_name, self.nominal_fps = name, fps
        self._set_state("running")
        self.opened.emit(name, fps)
        warnings = getattr(self.source, "warnings", None)
        if warnings:
            # a recovered recording: keep the warning on screen (banner) until dismissed
            text = "Replay: " + " ".join(warnings)
            self.context.status_message.emit(text)
            self.context.source_error.emit(text)

    @Slot(int)
    def _on_frame_ready(self, generation: int) -> None:
        if not self._current(generation):
            return
        item = self._thread.take()
        if item is None:
            return
        frame, t_capture = item
        if self.state == "ended":        # a held replay was stepped / resumed again
            self._set_state("running")
        self.last_frame = frame
        self.frames_shown += 1
        self.context.frame_arrived.emit(frame)
        lat = time.monotonic() - t_capture
        self.latency_s = lat if self.latency_s is None else 0.8 * self.latency_s + 0.2 * lat

    @Slot(int, str)
    def _on_failed(self, generation: int, message: str) -> None:
        if not self._current(generation):
            return
        self.error = message
        self._set_state("error")
        self.context.source_error.emit(message)

    @Slot(int)
    def _on_ended(self, generation: int) -> None:
        if self._current(generation):
            self._set_state("ended")
            held = self._thread.hold_at_end
            self.context.status_message.emit(f"End of {self.source_name or self.spec}."
                                             + (" Paused on the last frame: seek or step to go on." if held else ""))

    @Slot(int, str)
    def _on_recording_started(self, generation: int, folder: str) -> None:
        self.recording_folder = folder
        self.recording_changed.emit(True, folder)

    @Slot(int, str, int, str)
    def _on_recording_stopped(self, generation: int, folder: str, frames: int, error: str) -> None:
        self.recording_changed.emit(False, folder)
        self.recording_finished.emit(folder, frames, error)
        if error:
            self.context.source_error.emit(error)
        else:
            self.context.status_message.emit(f"Recorded {frames} frames to {folder}.")
