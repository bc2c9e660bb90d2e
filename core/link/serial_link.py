"""The offset link: its own thread, a serial port, reconnection, and never blocking the pipeline.

    link = SerialLink("/dev/ttyUSB0", baud=115200, framing="binary")
    link.start(); link.set_active(True)
    link.submit(Measurement(...))            # from the pipeline thread: never blocks
    link.stats()                             # counters for the link panel
    link.stop()

* ``submit`` puts the measurement on a bounded queue and returns at once; when the queue is
  full the *oldest* waiting measurement is dropped (counted) - a stalled port never holds the
  pipeline back, and a burst never delays the freshest value behind old ones for long.
* The link thread sends each queued measurement once, through ``SafetyGate`` (hold, clamps,
  staleness), numbers every frame it sends (offsets and heartbeats share one u16 sequence),
  sends heartbeats at the set rate when nothing is due, and watchdog holds while tracking is
  active and the pipeline is silent.
* A write or read error, or a port that vanished, is reported (``on_event`` and ``stats``):
  the port is closed and reopened every ``reconnect_s`` until it is back. Measurements that
  arrive meanwhile are dropped (counted, never sent late as fresh).
* It reads the controller's acknowledgements (same framing) and counts them, with the status
  bits the controller reports.

Latency: frame-to-serial = time from the frame's capture to the return of the port write.
"""
from __future__ import annotations

import queue
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from core.link.protocol import (ACK_CRC_ERROR, ACK_SEQ_GAP, TYPE_ACK, OffsetFrame, StreamDecoder, encode)
from core.link.safety import Measurement, SafetyGate, SafetyParams

EventFn = Callable[[str, dict], None]


@dataclass
class LinkStats:
    connected: bool = False
    port: str = ""
    framing: str = "binary"
    sent: int = 0
    offsets_valid: int = 0
    clamped: int = 0
    holds: int = 0
    stale: int = 0
    watchdog: int = 0
    heartbeats: int = 0
    dropped_queue: int = 0
    dropped_disconnected: int = 0
    write_errors: int = 0
    disconnects: int = 0
    reconnects: int = 0
    acks: int = 0
    ack_status_errors: int = 0
    rx_crc_errors: int = 0
    last_seq: int | None = None
    last_ack_seq: int | None = None
    last_applied_um: int | None = None
    last_error: str = ""
    frames_per_s: float = 0.0
    latency_p50_ms: float | None = None
    latency_p99_ms: float | None = None
    latency_max_ms: float | None = None
    latencies_ms: list[float] = field(default_factory=list)


def _default_opener(port: str, baud: int, write_timeout: float):
    import serial

    return serial.Serial(port, baudrate=baud, timeout=0, write_timeout=write_timeout)


class SerialLink:
    """Serial offset link running in its own thread (see the module docstring).

    Args:
        port: device path (``/dev/ttyUSB0``, a pty, ``COM3``) or a pyserial URL.
        baud: line speed.
        framing: "binary" or "ascii".
        safety: clamps, rates, watchdog (``core.link.safety.SafetyParams``).
        queue_size: measurements waiting at most; the oldest is dropped beyond.
        reconnect_s: period of reopen attempts while disconnected.
        write_timeout_s: a write that cannot complete in this time counts as a port failure.
        on_event: ``f(kind, info)`` called on the link thread: "connected", "disconnected",
            "sent" (every frame: seq, type, flags, dy_um, t_us, latency_ms), "ack", "error".
        opener: ``f(port, baud, write_timeout) -> serial-like`` (tests, other transports).
        keep_latencies: number of latency samples kept for the percentiles.
    """

    def __init__(self, port: str, baud: int = 115200, framing: str = "binary",
                 safety: SafetyParams = SafetyParams(), queue_size: int = 256, reconnect_s: float = 0.2,
                 write_timeout_s: float = 0.05, on_event: EventFn | None = None, opener=None,
                 keep_latencies: int = 20000) -> None:
        if framing not in ("binary", "ascii"):
            raise ValueError(f"unknown framing {framing!r}")
        self.port, self.baud, self.framing = port, int(baud), framing
        self.gate = SafetyGate(safety)
        self.safety = safety
        self.reconnect_s = reconnect_s
        self.write_timeout_s = write_timeout_s
        self.on_event = on_event
        self._opener = opener or _default_opener
        self._q: queue.Queue[Measurement] = queue.Queue(maxsize=max(1, queue_size))
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ser = None
        self._seq = 0
        self._t0 = time.perf_counter()
        self._active = False
        self._last_measure_t: float | None = None
        self._last_send_t = 0.0
        self._decoder = StreamDecoder(framing)
        self._lock = threading.Lock()
        self._s = LinkStats(port=port, framing=framing)
        self._lat: deque[float] = deque(maxlen=keep_latencies)
        self._sent_times: deque[float] = deque(maxlen=4096)
        self._next_open = 0.0

    # ------------------------------------------------------------------ public (any thread)
    def start(self) -> "SerialLink":
        if self._thread is None:
            self._t0 = time.perf_counter()
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name=f"offset-link {self.port}", daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> bool:
        """Stop the thread and close the port; True when the thread ended in time."""
        self._stop.set()
        t = self._thread
        if t is not None:
            t.join(timeout)
            if t.is_alive():
                return False
        self._thread = None
        self._close("stopped", report=False)
        return True

    @property
    def t0(self) -> float:
        """perf_counter time of the stream start (t_us = 0)."""
        return self._t0

    def set_active(self, active: bool) -> None:
        """Tracking on (offsets expected, watchdog armed) or off (heartbeats only)."""
        with self._lock:
            self._active = bool(active)
            self._last_measure_t = time.perf_counter() if active else None
            if active:
                self.gate.reset()

    def submit(self, m: Measurement) -> bool:
        """Queue a measurement; never blocks. False when an older one had to be dropped."""
        with self._lock:
            self._last_measure_t = time.perf_counter()
        try:
            self._q.put_nowait(m)
            return True
        except queue.Full:
            try:
                self._q.get_nowait()
            except queue.Empty:
                pass
            with self._lock:
                self._s.dropped_queue += 1
            try:
                self._q.put_nowait(m)
            except queue.Full:
                pass
            return False

    def stats(self, with_latencies: bool = False) -> LinkStats:
        """A snapshot of the counters (latency percentiles over the kept samples)."""
        with self._lock:
            s = LinkStats(**{k: v for k, v in self._s.__dict__.items() if k != "latencies_ms"})
            lat = np.array(self._lat) if self._lat else None
            now = time.perf_counter()
            s.frames_per_s = float(sum(1 for t in self._sent_times if now - t <= 1.0))
        if lat is not None and lat.size:
            s.latency_p50_ms = float(np.percentile(lat, 50))
            s.latency_p99_ms = float(np.percentile(lat, 99))
            s.latency_max_ms = float(lat.max())
            if with_latencies:
                s.latencies_ms = lat.tolist()
        return s

    @property
    def pending(self) -> int:
        """Measurements waiting to be sent."""
        return self._q.qsize()

    @property
    def connected(self) -> bool:
        return self._s.connected

    # ------------------------------------------------------------------ link thread
    def _emit(self, kind: str, info: dict) -> None:
        if self.on_event is not None:
            try:
                self.on_event(kind, info)
            except Exception:  # noqa: BLE001 - a broken listener must not stop the link
                pass

    def _open(self) -> bool:
        now = time.perf_counter()
        if now < self._next_open:
            return False
        self._next_open = now + self.reconnect_s
        try:
            self._ser = self._opener(self.port, self.baud, self.write_timeout_s)
        except Exception as exc:  # noqa: BLE001 - any failure to open = not connected
            with self._lock:
                self._s.last_error = f"cannot open {self.port}: {exc}"
            self._ser = None
            return False
        self._decoder = StreamDecoder(self.framing)
        with self._lock:
            was = self._s.disconnects > 0
            self._s.connected = True
            if was:
                self._s.reconnects += 1
        self._emit("connected", {"port": self.port, "reconnect": was})
        return True

    def _close(self, why: str, report: bool = True) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except Exception:  # noqa: BLE001
                pass
        with self._lock:
            was = self._s.connected
            self._s.connected = False
            if report and was:
                self._s.disconnects += 1
                self._s.last_error = why
        if report and was:
            self._emit("disconnected", {"port": self.port, "error": why})

    def _t_us(self, t: float) -> int:
        return int(max(0.0, (t - self._t0) * 1e6)) & 0xFFFFFFFF

    def _send(self, f: OffsetFrame, kind: str, t_capture: float | None, index: int = -1) -> bool:
        seq = self._seq
        f = OffsetFrame(f.type, seq, f.t_us, f.dy_um, f.dz_um, f.quality, f.flags)
        data = encode(f, self.framing)
        try:
            n = self._ser.write(data)
            if n is not None and n != len(data):
                raise OSError(f"short write ({n} of {len(data)} bytes)")
        except Exception as exc:  # noqa: BLE001 - SerialException, SerialTimeoutException, OSError
            with self._lock:
                self._s.write_errors += 1
            self._seq = (self._seq + 1) & 0xFFFF  # it may have partly reached the wire
            self._close(f"write failed on {self.port}: {exc}")
            return False
        t_done = time.perf_counter()
        self._seq = (seq + 1) & 0xFFFF
        self._last_send_t = t_done
        lat = (t_done - t_capture) * 1e3 if t_capture is not None else None
        with self._lock:
            s = self._s
            s.sent += 1
            s.last_seq = seq
            if kind == "valid":
                s.offsets_valid += 1
            elif kind == "clamped":
                s.offsets_valid += 1
                s.clamped += 1
            elif kind == "hold":
                s.holds += 1
            elif kind == "stale":
                s.stale += 1
                s.holds += 1
            elif kind == "watchdog":
                s.watchdog += 1
                s.holds += 1
            elif kind == "heartbeat":
                s.heartbeats += 1
            if lat is not None and kind in ("valid", "clamped", "hold"):
                self._lat.append(lat)
            self._sent_times.append(t_done)
        self._emit("sent", {"seq": seq, "type": f.type, "kind": kind, "flags": f.flags, "dy_um": f.dy_um,
                            "dz_um": f.dz_um, "quality": f.quality, "t_us": f.t_us, "index": index,
                            "latency_ms": lat})
        return True

    def _read_acks(self) -> None:
        try:
            n = self._ser.in_waiting
            data = self._ser.read(n) if n else b""
        except Exception as exc:  # noqa: BLE001
            self._close(f"read failed on {self.port}: {exc}")
            return
        if not data:
            return
        for f in self._decoder.feed(data):
            if f.type != TYPE_ACK:
                continue
            with self._lock:
                self._s.acks += 1
                self._s.last_ack_seq = f.seq
                self._s.last_applied_um = f.dy_um
                if f.flags & (ACK_CRC_ERROR | ACK_SEQ_GAP):
                    self._s.ack_status_errors += 1
            self._emit("ack", {"seq": f.seq, "applied_um": f.dy_um, "status": f.flags})
        with self._lock:
            self._s.rx_crc_errors = self._decoder.crc_errors

    def _run(self) -> None:
        hb_period = 1.0 / max(0.1, self.safety.heartbeat_hz)
        while not self._stop.is_set():
            if self._ser is None and not self._open():
                # disconnected: drop what arrives (never sent late), wait for the next attempt
                n = 0
                try:
                    while True:
                        self._q.get_nowait()
                        n += 1
                except queue.Empty:
                    pass
                try:
                    self._q.get(timeout=min(self.reconnect_s, 0.05))
                    n += 1
                except queue.Empty:
                    pass
                if n:
                    with self._lock:
                        self._s.dropped_disconnected += n
                continue
            now = time.perf_counter()
            wait = max(0.0, self._last_send_t + hb_period - now)
            try:
                m = self._q.get(timeout=min(wait, 0.05))
            except queue.Empty:
                m = None
            if self._ser is None:
                continue
            now = time.perf_counter()
            if m is not None:
                f, kind = self.gate.offset(m, now, self._t_us(m.t_capture))
                if not self._send(f, kind, m.t_capture, m.index):
                    continue
                k = 0
                while self._ser is not None:  # drain a burst without waiting
                    try:
                        m = self._q.get_nowait()
                    except queue.Empty:
                        break
                    f, kind = self.gate.offset(m, time.perf_counter(), self._t_us(m.t_capture))
                    self._send(f, kind, m.t_capture, m.index)
                    k += 1
                    if k % 16 == 0 and self._ser is not None:
                        self._read_acks()
            elif now - self._last_send_t >= hb_period:
                with self._lock:
                    active, last = self._active, self._last_measure_t
                if active and last is not None and now - last > self.safety.watchdog_s:
                    self._send(self.gate.watchdog(self._t_us(now)), "watchdog", None)
                else:
                    self._send(self.gate.heartbeat(self._t_us(now)), "heartbeat", None)
            if self._ser is not None:
                self._read_acks()
        self._close("stopped", report=False)
