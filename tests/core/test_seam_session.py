"""The tracking session: capture times from the frames (a late frame is stale, not fresh),
ROIs checked against the image, an unlit first frame held instead of ending the session."""
from __future__ import annotations

import time

import numpy as np
import pytest

from core.errors import InputError
from core.frame import Frame
from core.link.protocol import FLAG_HOLD, FLAG_VALID, FLAG_WATCHDOG
from core.link.safety import SafetyParams
from core.link.serial_link import SerialLink
from core.seam.model_file import load_model
from core.seam.pipeline import SeamConfig, SeamPipeline
from core.seam.session import CaptureClock, TrackingSession
from core.sim.controller import VirtualController, wait_for
from core.sim.ktig import KtigScene


@pytest.fixture(scope="module")
def frames() -> list[Frame]:
    scene = KtigScene(seed=12)
    return [scene.render(i) for i in range(300, 318)]


class LateCamera:
    """A live source (no ``realtime`` attribute, like a camera): frames captured on schedule at
    ``fps``; frame ``late_index`` reaches the reader ``late_s`` late (a driver / transfer stall),
    the frames behind it come as soon as they can (as a camera's buffer delivers them)."""

    name = "test:late-camera"

    def __init__(self, frames: list[Frame], fps: float, late_index: int, late_s: float) -> None:
        self.frames, self.nominal_fps, self.late_index, self.late_s = frames, fps, late_index, late_s
        self.i = 0
        self.t0: float | None = None
        self.read_late_s: dict[int, float] = {}  # how late each frame was read (truth)

    def read(self) -> Frame | None:
        if self.i >= len(self.frames):
            return None
        now = time.perf_counter()
        if self.t0 is None:
            self.t0 = now
        due = self.t0 + self.i / self.nominal_fps + (self.late_s if self.i == self.late_index else 0.0)
        if due > now:
            time.sleep(due - now)
        src = self.frames[self.i]
        f = Frame(self.i, self.i / self.nominal_fps, src.image, meta=dict(src.meta))
        self.read_late_s[self.i] = time.perf_counter() - (self.t0 + self.i / self.nominal_fps)
        self.i += 1
        return f

    def close(self) -> None:
        pass


def test_a_frame_that_reaches_the_pipeline_late_is_sent_stale_not_fresh(pty_pair, frames):
    a, b, _ = pty_pair
    ctl = VirtualController(b).start()
    sent: list[dict] = []
    link = SerialLink(a, safety=SafetyParams(max_age_s=0.1, watchdog_s=0.5),
                      on_event=lambda k, i: sent.append(i) if k == "sent" else None)
    src = LateCamera(frames, fps=20.0, late_index=9, late_s=0.3)
    try:
        assert wait_for(lambda: ctl.stats().connected, 5)
        link.start()
        assert wait_for(lambda: link.connected, 5)
        summary = TrackingSession(src, SeamPipeline(load_model()), link).run()
    finally:
        link.stop()
        ctl.stop()
    by_index = {f["index"]: f for f in sent if f["type"] == 1 and f["index"] >= 0}
    assert summary.frames_processed == len(frames)
    late = by_index[9]
    assert late["kind"] == "stale" and late["flags"] == FLAG_HOLD | FLAG_WATCHDOG and late["dy_um"] == 0
    # every frame read more than max_age after its capture (+ a margin for the pipeline and the
    # link, which only add to the age) is held; the stream recovers once the camera caught up
    for i, f in by_index.items():
        if src.read_late_s[i] > 0.1:
            assert not f["flags"] & FLAG_VALID, (i, src.read_late_s[i], f)
    assert summary.source_delay_p99_ms >= 250  # the delay is measured...
    assert summary.stale >= 1 and summary.clock_resyncs == 0
    tail = [by_index[i] for i in range(14, len(frames)) if src.read_late_s[i] < 0.05]
    assert any(f["flags"] & FLAG_VALID for f in tail)  # ... and tracking resumes after it


def test_capture_clock_maps_by_the_tightest_offset_and_resyncs_on_a_jump():
    c = CaptureClock(live=True, resync_s=0.45)
    assert c.capture(0.0, 100.0) == 100.0
    assert c.capture(0.05, 100.08) == pytest.approx(100.05)   # read 30 ms after its capture
    assert c.capture(0.10, 100.099) == pytest.approx(100.099)  # earlier than expected: new offset
    assert c.capture(0.15, 100.149 + 0.2) == pytest.approx(100.149)  # a 200 ms stall is seen
    t = c.capture(0.20, 100.199 + 0.6)                         # a 0.6 s jump: the source re-anchored
    assert t == pytest.approx(100.199) and c.resyncs == 1       # this frame stays late (stale) ...
    assert c.capture(0.25, 100.849) == pytest.approx(100.849)   # ... the next ones map anew
    assert CaptureClock(live=False).capture(5.0, 7.0) == 7.0    # not real-time: stamped when read
    # a source that renders when asked (simulator, replay) captured nothing before read() was
    # called: a backlog behind a slow consumer does not age its frames, its rendering does
    d = CaptureClock(live=True, on_demand=True)
    d.capture(0.0, 10.0, 9.99)
    assert d.capture(0.1, 10.4, 10.37) == pytest.approx(10.37)


def test_rois_outside_the_image_are_an_error_and_never_a_crash(frames):
    model = load_model()
    pipe = SeamPipeline(model, SeamConfig(arc_roi=(5000, 5000, 100, 100)))
    with pytest.raises(InputError) as e:
        pipe.check_rois(frames[0].image.shape)
    assert "5000,5000,100,100" in str(e.value) and "1280 x 1024" in str(e.value)
    r = pipe.process(frames[0])  # used anyway: a hold with the reason, no exception
    assert not r.valid and r.deviation_mm is None and r.reason
    pipe = SeamPipeline(model, SeamConfig(arc_roi=(417, 284, 459, 143), search_roi=(1250, 1000, 300, 300)))
    with pytest.raises(InputError, match="search band"):
        pipe.check_rois(frames[0].image.shape)
    r = pipe.process(frames[0])
    assert not r.valid and "outside" in r.reason
    with pytest.raises(InputError, match="smaller than 64 x 128"):
        SeamPipeline(model, SeamConfig(search_roi=(500, 400, 60, 60))).check_rois(frames[0].image.shape)

    class Once:
        name, nominal_fps = "test", 25.0

        def __init__(self):
            self.n = 0

        def read(self):
            self.n += 1
            return frames[0] if self.n <= 3 else None

        def close(self):
            pass

    with pytest.raises(InputError, match="does not lie inside"):
        TrackingSession(Once(), SeamPipeline(model, SeamConfig(arc_roi=(5000, 5000, 100, 100)))).run()


def test_an_unlit_first_frame_is_held_and_tracking_starts_when_the_arc_appears(frames):
    black = Frame(0, 0.0, np.zeros_like(frames[0].image))
    seq = [black, black] + [Frame(i + 2, (i + 2) / 15, f.image, meta=f.meta) for i, f in enumerate(frames[:6])]

    class Src:
        name, nominal_fps, realtime = "test", 15.0, False

        def __init__(self):
            self.i = 0

        def read(self):
            if self.i >= len(seq):
                return None
            self.i += 1
            return seq[self.i - 1]

        def close(self):
            pass

    results = []
    s = TrackingSession(Src(), SeamPipeline(load_model()), on_result=lambda r, f: results.append(r)).run()
    assert s.frames_processed == len(seq)
    assert not results[0].valid and "set-up" in results[0].reason and "arc" in results[0].reason
    assert not results[1].valid
    assert sum(r.valid for r in results[2:]) >= 4  # located on the first lit frame, then tracked
