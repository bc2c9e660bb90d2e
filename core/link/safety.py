"""What may be sent to the controller: clamps, rate limit, hold, watchdog, staleness.

An offset moves a welding torch, so every frame is decided here, on the link's thread, from
the pipeline's measurement and the time:

* **hold** (flag bit1, valid bit0 clear, dy = dz = 0) when the measurement is not valid
  (no seam, an outlier, a track not yet confirmed) or its quality is below ``min_quality``;
  the controller keeps its current correction. A held frame never carries a number.
* **stale** data: a measurement older than ``max_age_s`` when its turn comes is sent as hold
  with the watchdog flag (bit3), never as a fresh value.
* **watchdog** (bit3 + hold) frames at the heartbeat rate while tracking is active and no
  measurement arrived for ``watchdog_s`` (the pipeline stalled); their ``t_us`` repeats the
  capture time of the newest measurement sent (0 before the first), so ``t_us`` never
  decreases over offset frames.
* the age is judged when the line has room for the frame (``core.link.serial_link``), i.e.
  at write time, not when the measurement was taken off the queue.
* **clamp** (bit2, still valid): |dy| above ``max_offset_mm`` is cut to it; a change against
  the last valid value sent faster than ``max_rate_mm_s`` (over the capture-time difference)
  is cut to that rate.
* **heartbeat** frames (type 2) at ``heartbeat_hz`` when no offset is due (idle link).

``quality`` = round(100 x confidence) on every offset frame, held or not.
"""
from __future__ import annotations

from dataclasses import dataclass

from core.link.protocol import (FLAG_CLAMPED, FLAG_HOLD, FLAG_VALID, FLAG_WATCHDOG, TYPE_HEARTBEAT, TYPE_OFFSET,
                                OffsetFrame)


@dataclass(frozen=True)
class SafetyParams:
    max_offset_mm: float = 2.5     #: |dy| limit
    max_rate_mm_s: float = 10.0    #: rate-of-change limit of dy between valid frames
    min_quality: int = 50          #: below this (0-100) an offset is held
    watchdog_s: float = 0.1        #: no measurement for this long while active -> watchdog hold
    max_age_s: float = 0.1         #: a measurement older than this at send time is held (stale)
    heartbeat_hz: float = 10.0     #: heartbeat / watchdog frame rate when no offset is due


@dataclass(frozen=True)
class Measurement:
    """One pipeline output handed to the link.

    Attributes:
        t_capture: capture time of the frame, ``time.perf_counter()`` seconds.
        valid: the pipeline says this value may be used.
        dy_mm: lateral deviation seam minus torch (mm, + = image right); None when not valid.
        confidence: 0..1.
        dz_mm: vertical deviation (mm) when known.
        index: frame index (for the record).
    """

    t_capture: float
    valid: bool
    dy_mm: float | None
    confidence: float
    dz_mm: float | None = None
    index: int = -1


class SafetyGate:
    """Turns measurements and time into protocol frames (without sequence numbers)."""

    def __init__(self, params: SafetyParams = SafetyParams()) -> None:
        self.p = params
        self.last_valid_dy_mm: float | None = None
        self.last_valid_t: float | None = None

    def reset(self) -> None:
        self.last_valid_dy_mm = None
        self.last_valid_t = None

    def offset(self, m: Measurement, now: float, t_us: int) -> tuple[OffsetFrame, str]:
        """Frame for measurement ``m`` sent at ``now`` (perf_counter s); (frame, what) with what
        in "valid", "clamped", "hold", "stale"."""
        p = self.p
        q = int(round(max(0.0, min(1.0, m.confidence)) * 100))
        if now - m.t_capture > p.max_age_s:
            return OffsetFrame(TYPE_OFFSET, 0, t_us, 0, 0, q, FLAG_HOLD | FLAG_WATCHDOG), "stale"
        if not m.valid or m.dy_mm is None or q < p.min_quality:
            return OffsetFrame(TYPE_OFFSET, 0, t_us, 0, 0, q, FLAG_HOLD), "hold"
        dy = float(m.dy_mm)
        flags = FLAG_VALID
        if abs(dy) > p.max_offset_mm:
            dy = p.max_offset_mm if dy > 0 else -p.max_offset_mm
            flags |= FLAG_CLAMPED
        if self.last_valid_dy_mm is not None and self.last_valid_t is not None:
            dt = max(0.0, m.t_capture - self.last_valid_t)
            step = p.max_rate_mm_s * dt
            if abs(dy - self.last_valid_dy_mm) > step:
                dy = self.last_valid_dy_mm + (step if dy > self.last_valid_dy_mm else -step)
                flags |= FLAG_CLAMPED
        self.last_valid_dy_mm, self.last_valid_t = dy, m.t_capture
        dz = int(round(m.dz_mm * 1000)) if m.dz_mm is not None else 0
        return (OffsetFrame(TYPE_OFFSET, 0, t_us, int(round(dy * 1000)), dz, q, flags),
                "clamped" if flags & FLAG_CLAMPED else "valid")

    def stale(self, m: Measurement, t_us: int) -> OffsetFrame:
        """Hold + watchdog frame for a measurement that must not be used (too old, or captured
        before a frame already sent)."""
        q = int(round(max(0.0, min(1.0, m.confidence)) * 100))
        return OffsetFrame(TYPE_OFFSET, 0, t_us, 0, 0, q, FLAG_HOLD | FLAG_WATCHDOG)

    def watchdog(self, t_us: int) -> OffsetFrame:
        """Hold frame sent while the pipeline is stalled. ``t_us``: the capture time of the newest
        measurement already sent (the link passes it), so that t_us never decreases over offset
        frames and the data age keeps growing while the pipeline is silent."""
        return OffsetFrame(TYPE_OFFSET, 0, t_us, 0, 0, 0, FLAG_HOLD | FLAG_WATCHDOG)

    def heartbeat(self, t_us: int) -> OffsetFrame:
        return OffsetFrame(TYPE_HEARTBEAT, 0, t_us, 0, 0, 0, 0)
