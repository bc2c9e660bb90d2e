"""A live tracking session: source -> seam pipeline -> offset link (+ recording), one thread.

Shared by ``weldscope track`` (headless) and the Inspect > Seam tracking page, so both behave
the same. The session thread reads a frame, maps its capture time to the link's clock, runs the
pipeline and hands the measurement to the link (``SerialLink.submit`` never blocks); the link
sends from its own thread.

Capture time (``CaptureClock``): for a source on a live clock (a camera, a real-time simulator
or replay) the frame's own ``t_s`` is mapped onto ``time.perf_counter`` by the tightest offset
seen so far (a frame cannot be read before it was captured), so the time a frame spent in the
driver, in transfer or waiting behind a slow pipeline counts in the stale check and in the
latency; a constant delay (the same for every frame) cannot be seen this way. A source that
makes its frames when asked (the simulator and replays, which have a ``realtime`` attribute)
cannot have captured a frame before ``read()`` was called, so its capture time is at least
that call (its rendering counts, a backlog behind a slow consumer does not: a camera would have
dropped those frames). A source that is not real-time (``realtime=False``: frames as fast as
they can be made, ``t_s`` is simulated time) is stamped when it is read. A jump of the apparent
delay by more than ``resync_s`` (0.45 s) is taken as the source's clock re-anchoring: that frame
keeps the old mapping (it goes out as stale) and the mapping restarts on it (``clock_resyncs``). Recording runs in a third thread behind a bounded queue: frames it cannot keep up
with are dropped from the recording (counted), never from tracking; results and every frame
sent on the link are always recorded (they are small).

    session = TrackingSession(source, pipeline, link, recorder=RecordingWriter(...))
    summary = session.run()        # blocking; or start() / stop() from a GUI
"""
from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from core.errors import WeldscopeError
from core.frame import Frame
from core.link.safety import Measurement
from core.seam.pipeline import SeamPipeline, SeamResult

ResultFn = Callable[[SeamResult, Frame], None]


class _Recorder:
    """Writes to a RecordingWriter from its own thread (the writer is not thread-safe)."""

    def __init__(self, writer, max_frames_queued: int = 8) -> None:
        self.writer = writer
        self._q: queue.Queue = queue.Queue()
        self._frames_waiting = 0
        self._max = max_frames_queued
        self._lock = threading.Lock()
        self.frames_written = 0
        self.frames_dropped = 0
        self.error = ""
        self._t = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._t.start()

    def frame(self, frame: Frame) -> None:
        with self._lock:
            if self._frames_waiting >= self._max:
                self.frames_dropped += 1
                return
            self._frames_waiting += 1
        self._q.put(("frame", frame))

    def event(self, stream: str, record: dict) -> None:
        self._q.put(("event", (stream, record)))

    def close(self, timeout: float = 10.0) -> None:
        self._q.put(("close", None))
        self._t.join(timeout)

    def _run(self) -> None:
        while True:
            kind, item = self._q.get()
            try:
                if kind == "frame":
                    with self._lock:
                        self._frames_waiting -= 1
                    self.writer.append(item)
                    self.frames_written += 1
                elif kind == "event":
                    self.writer.append_event(*item)
                else:
                    self.writer.close()
                    return
            except Exception as exc:  # noqa: BLE001 - a full disk must not stop tracking
                self.error = str(exc)


class CaptureClock:
    """Maps a source's frame times ``t_s`` (s since its stream start) to ``time.perf_counter``.

    ``capture(t_s, t_read, t_call)``: the frame's capture time on the perf_counter clock, never
    after ``t_read`` (when ``read()`` returned) and, for an on-demand source, never before
    ``t_call`` (when ``read()`` was called). See the module docstring."""

    def __init__(self, live: bool = True, on_demand: bool = False, resync_s: float = 0.45) -> None:
        self.live = live
        self.on_demand = on_demand
        self.resync_s = resync_s
        self.offset: float | None = None
        self.resyncs = 0

    def capture(self, t_s: float | None, t_read: float, t_call: float | None = None) -> float:
        if not self.live or t_s is None or not np.isfinite(t_s):
            return t_read
        d = t_read - float(t_s)
        if self.offset is None or d < self.offset:
            self.offset = d  # the tightest bound: this frame arrived with the least delay yet
            return t_read
        t_cap = float(t_s) + self.offset
        if d - self.offset > self.resync_s:
            self.offset = d  # the source's clock jumped: this frame stays late, the next ones map anew
            self.resyncs += 1
        if self.on_demand and t_call is not None:
            t_cap = max(t_cap, min(t_call, t_read))
        return t_cap


def _reason_key(reason: str) -> str:
    """Group hold reasons: "low confidence 0.30 (seam point: ...)" -> "low confidence (seam point)"."""
    if not reason:
        return "hold"
    head, _, rest = reason.partition(" (")
    if head.startswith("low confidence"):
        return f"low confidence ({rest.split(':')[0]})" if rest else "low confidence"
    return head.split(":")[0]


@dataclass
class SessionSummary:
    frames_processed: int
    valid: int
    held: int
    sent: int
    sent_valid: int
    sent_held: int
    heartbeats: int
    watchdog: int
    clamped: int
    dropped_by_link: int
    link_disconnects: int
    acks: int
    pipeline_p50_ms: float | None
    pipeline_p99_ms: float | None
    latency_p50_ms: float | None          #: frame capture -> serial write
    latency_p99_ms: float | None
    duration_s: float
    frames_per_s: float
    error_mean_abs_mm: float | None = None   #: vs simulator truth, valid frames
    error_max_abs_mm: float | None = None
    recorded_frames: int | None = None
    recorded_frames_dropped: int | None = None
    hold_reasons: dict | None = None
    setup_ms: float | None = None           #: one-time ROI set-up before the first frame
    pipeline_cpu_p50_ms: float | None = None  #: CPU time per frame (independent of other load)
    pipeline_cpu_p99_ms: float | None = None
    source_delay_p50_ms: float | None = None  #: frame read minus mapped capture time
    source_delay_p99_ms: float | None = None
    clock_resyncs: int = 0
    stale: int = 0                            #: offsets sent as hold because they were too old
    dropped_blocked: int = 0                  #: measurements not sent: the line took no data
    controller_silences: int = 0              #: times the controller stopped acknowledging
    unacknowledged: int = 0                   #: frames no acknowledgement covered

    def to_dict(self) -> dict:
        return dict(self.__dict__)


class TrackingSession:
    """Run a source through the pipeline into the link (see the module docstring).

    Args:
        source: a FrameSource (``core.sources.open_source``).
        pipeline: a SeamPipeline.
        link: a SerialLink (started here if not running), or None (no output).
        recorder: a ``core.io.recording.RecordingWriter`` or None.
        frames: stop after this many frames (None: until the source ends or ``stop``).
        rate_hz: pace the loop at this frame rate (None: as the source delivers).
        on_result: ``f(result, frame)`` called on the session thread after each frame.
        keep_stages: "every" / "none" / an int k (stage data every k-th frame, for display).
    """

    def __init__(self, source, pipeline: SeamPipeline, link=None, recorder=None, frames: int | None = None,
                 rate_hz: float | None = None, on_result: ResultFn | None = None, keep_stages: Any = "none") -> None:
        self.source = source
        self.pipeline = pipeline
        self.link = link
        self.rec = _Recorder(recorder) if recorder is not None else None
        self.frames = frames
        self.rate_hz = rate_hz
        self.on_result = on_result
        self.keep_stages = keep_stages
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._times: list[float] = []
        self._cpu: list[float] = []
        self._errors: list[float] = []
        self._delays: list[float] = []
        self._reasons: dict[str, int] = {}
        self.clock = CaptureClock(live=bool(getattr(source, "realtime", True)), on_demand=hasattr(source, "realtime"))
        self.processed = self.valid = self.held = 0
        self.summary: SessionSummary | None = None
        self.setup_ms: float | None = None
        self.error: BaseException | None = None
        self._rec_lock = threading.Lock()
        if self.link is not None:
            prev = self.link.on_event

            def on_event(kind: str, info: dict, _prev=prev) -> None:
                rec = self.rec
                if rec is not None and kind in ("sent", "ack", "connected", "disconnected"):
                    rec.event("link", {**info, "event": kind, "t": time.time()})
                if _prev is not None:
                    _prev(kind, info)

            self.link.on_event = on_event

    # ------------------------------------------------------------------ recording
    def start_recording(self, writer) -> None:
        """Record from the next frame on (frames, results, every sent link frame)."""
        with self._rec_lock:
            if self.rec is None:
                self.rec = _Recorder(writer)

    def stop_recording(self) -> dict | None:
        """Stop recording, close the writer; returns {"frames", "dropped", "error"}."""
        with self._rec_lock:
            rec, self.rec = self.rec, None
        if rec is None:
            return None
        rec.close()
        return {"frames": rec.frames_written, "dropped": rec.frames_dropped, "error": rec.error,
                "folder": str(getattr(rec.writer, "folder", ""))}

    # ------------------------------------------------------------------ control
    def start(self) -> "TrackingSession":
        self._thread = threading.Thread(target=self._safe_run, name="tracking-session", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> bool:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            return not self._thread.is_alive()
        return True

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _safe_run(self) -> None:
        try:
            self.run()
        except BaseException as exc:  # noqa: BLE001 - reported to the owner
            self.error = exc

    def _want_stages(self, i: int) -> bool:
        k = self.keep_stages
        if k == "every":
            return True
        if isinstance(k, int) and k > 0:
            return i % k == 0
        return False

    # ------------------------------------------------------------------ loop
    def run(self) -> SessionSummary:
        link = self.link
        if link is not None:
            if link._thread is None:
                link.start()
            link.set_active(True)
        period = 1.0 / self.rate_hz if self.rate_hz else None
        t_start = time.perf_counter()
        next_t = t_start
        i = 0
        pending = None
        pending_t = None
        if self.pipeline.arc_roi is None or self.pipeline.search_roi is None or self.pipeline._checked_shape is None:
            # the ROIs given must fit the image; one-time set-up (ROI1, search band) before the
            # clock runs: not a per-frame cost (a frame where it fails - the arc not lit yet - is
            # held and the set-up is tried again on the next)
            pending_call = time.perf_counter()
            pending = self.source.read()
            pending_t = time.perf_counter()
            if pending is not None:
                self.pipeline.check_rois(pending.image.shape)  # InputError: the ROIs do not fit
                t0 = time.perf_counter()
                try:
                    if self.pipeline.arc_roi is None or self.pipeline.search_roi is None:
                        self.pipeline.setup(pending.image)
                        self.setup_ms = (time.perf_counter() - t0) * 1e3
                except WeldscopeError:
                    pass
            if link is not None:
                link.set_active(True)
            t_start = next_t = time.perf_counter()
        try:
            while not self._stop.is_set() and (self.frames is None or i < self.frames):
                if period is not None:
                    now = time.perf_counter()
                    if next_t > now:
                        time.sleep(next_t - now)
                    next_t = max(next_t + period, time.perf_counter() - period)
                if pending is not None:
                    frame, pending, t_read, t_call = pending, None, pending_t, pending_call
                else:
                    t_call = time.perf_counter()
                    frame = self.source.read()
                    t_read = time.perf_counter()
                if frame is None:
                    break
                t_cap = self.clock.capture(frame.t_s, t_read, t_call)
                self._delays.append((t_read - t_cap) * 1e3)
                res = self.pipeline.process(frame, keep_stages=self._want_stages(i))
                if link is not None:
                    link.submit(Measurement(t_cap, res.valid, res.deviation_mm, res.confidence, None, frame.index))
                self._account(res, frame)
                rec = self.rec
                if rec is not None:
                    rec.frame(frame)
                    rec.event("seam", {"index": frame.index, **res.to_dict()})
                if self.on_result is not None:
                    self.on_result(res, frame)
                i += 1
        finally:
            if link is not None:
                link.set_active(False)
            dur = time.perf_counter() - t_start
            time.sleep(0.05)  # let the link send what is queued before the counters are read
            rec = self.rec
            if rec is not None:
                rec.close()
            self.summary = self._summarise(dur)
        return self.summary

    def _account(self, res: SeamResult, frame: Frame) -> None:
        self.processed += 1
        self._times.append(res.elapsed_ms)
        if res.cpu_ms is not None:
            self._cpu.append(res.cpu_ms)
        if res.valid:
            self.valid += 1
            truth = (frame.meta or {}).get("truth") or {}
            if truth.get("deviation_mm") is not None:
                self._errors.append(float(truth["deviation_mm"]) - float(res.deviation_mm))
        else:
            self.held += 1
            key = _reason_key(res.reason)
            self._reasons[key] = self._reasons.get(key, 0) + 1

    def _summarise(self, dur: float) -> SessionSummary:
        t = np.array(self._times) if self._times else None
        ls = self.link.stats() if self.link is not None else None
        e = np.abs(np.array(self._errors)) if self._errors else None
        return SessionSummary(
            frames_processed=self.processed, valid=self.valid, held=self.held,
            sent=ls.sent if ls else 0, sent_valid=ls.offsets_valid if ls else 0, sent_held=ls.holds if ls else 0,
            heartbeats=ls.heartbeats if ls else 0, watchdog=ls.watchdog if ls else 0, clamped=ls.clamped if ls else 0,
            dropped_by_link=(ls.dropped_queue + ls.dropped_disconnected + ls.dropped_blocked) if ls else 0,
            link_disconnects=ls.disconnects if ls else 0, acks=ls.acks if ls else 0,
            pipeline_p50_ms=float(np.percentile(t, 50)) if t is not None else None,
            pipeline_p99_ms=float(np.percentile(t, 99)) if t is not None else None,
            latency_p50_ms=ls.latency_p50_ms if ls else None, latency_p99_ms=ls.latency_p99_ms if ls else None,
            duration_s=dur, frames_per_s=self.processed / dur if dur > 0 else 0.0,
            error_mean_abs_mm=float(e.mean()) if e is not None else None,
            error_max_abs_mm=float(e.max()) if e is not None else None,
            recorded_frames=self.rec.frames_written if self.rec else None,
            recorded_frames_dropped=self.rec.frames_dropped if self.rec else None,
            hold_reasons=dict(self._reasons), setup_ms=self.setup_ms,
            pipeline_cpu_p50_ms=float(np.percentile(self._cpu, 50)) if self._cpu else None,
            pipeline_cpu_p99_ms=float(np.percentile(self._cpu, 99)) if self._cpu else None,
            source_delay_p50_ms=float(np.percentile(self._delays, 50)) if self._delays else None,
            source_delay_p99_ms=float(np.percentile(self._delays, 99)) if self._delays else None,
            clock_resyncs=self.clock.resyncs,
            stale=ls.stale if ls else 0, dropped_blocked=ls.dropped_blocked if ls else 0,
            controller_silences=ls.silences if ls else 0, unacknowledged=ls.unacknowledged if ls else 0,
        )
