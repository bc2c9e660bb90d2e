"""The offset link: its own thread, a serial port, reconnection, and never blocking the pipeline.

    link = SerialLink("/dev/ttyUSB0", baud=115200, framing="binary")
    link.start(); link.set_active(True)
    link.submit(Measurement(...))            # from the pipeline thread: never blocks
    link.stats()                             # counters for the link panel
    link.stop()

* ``submit`` puts the measurement on a bounded queue and returns at once; when the queue is
  full the *oldest* waiting measurement is dropped (counted) - a stalled port never holds the
  pipeline back, and a burst never delays the freshest value behind old ones for long.
  ``submit`` shares no lock with the link thread.
* The link thread sends each queued measurement once, through ``SafetyGate`` (hold, clamps,
  staleness), numbers every frame it sends (offsets and heartbeats share one u16 sequence),
  sends heartbeats at the set rate when nothing is due, and watchdog holds while tracking is
  active and the pipeline is silent.
* **Writes** go straight to the port's file descriptor (non-blocking, ``select`` for room,
  partial writes continued: ``core.link.serial_io``, shared with the simulated controller).
  The age of a measurement is checked when the line has room for it, i.e. at write time. A
  line that takes no byte for ``write_timeout_s`` (the far end does not read, or flow control
  holds it) is **blocked**: reported ("blocked" / "unblocked"
  events, ``stats().line_blocked``), measurements are dropped meanwhile (counted, never sent
  late), a frame cut by it is completed first when the line frees. A blocked line is not a
  lost port: the port stays open. (pyserial's own ``write`` is not used on real ports: with a
  write timeout it raises "Write timeout" even after writing every byte when the thread was
  descheduled past the timeout, which on a loaded machine turned full writes into port
  failures and reconnections that threw away the controller's acknowledgements in flight.)
* A write or read error, or a port that vanished, is reported (``on_event`` and ``stats``):
  the port is closed and reopened every ``reconnect_s`` until it is back. Measurements that
  arrive meanwhile are dropped (counted, never sent late as fresh).
* It reads the controller's acknowledgements (same framing), counts them with the status bits
  the controller reports, and raises the **controller silent** alarm: once acknowledgements
  have been flowing (or from the start with ``require_acks``), a frame not acknowledged within
  ``ack_timeout_s`` (default 300 ms, the alarm time of common controller protocols) means the
  controller is not answering: "controller_silent" event, ``stats().controller_silent``,
  counted in ``silences``; "controller_answering" when acknowledgements resume, with how long
  it was silent and how many frames were never acknowledged (``unacknowledged``). A serial
  line gives no other sign that the far end stopped reading: without acknowledgements a dead
  reader cannot be detected.
* ``t_us`` of offset frames (type 1) never decreases (docs/offset-protocol.md): it is the
  capture time of the newest measurement sent; a watchdog hold repeats it (the data age grows
  during a stall), and a measurement captured before one already sent goes out as a stale hold.

Latency: frame-to-serial = time from the frame's capture to the end of the port write.
"""
from __future__ import annotations

import queue
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from core.link.protocol import (ACK_CRC_ERROR, ACK_SEQ_GAP, TYPE_ACK, TYPE_OFFSET, OffsetFrame, StreamDecoder,
                                encode)
from core.link.safety import Measurement, SafetyGate, SafetyParams
from core.link.serial_io import nonblocking_fd, wait_writable, write_within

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
    dropped_blocked: int = 0          #: measurements not sent because the line took no data
    write_errors: int = 0
    disconnects: int = 0
    reconnects: int = 0
    line_blocked: bool = False        #: the line takes no data now
    blocked_episodes: int = 0
    acks: int = 0
    ack_status_errors: int = 0
    rx_crc_errors: int = 0
    controller_silent: bool = False   #: frames sent are not acknowledged (see ack_timeout_s)
    silences: int = 0                 #: times the controller went silent
    unacknowledged: int = 0           #: frames no acknowledgement ever covered (after acks resumed)
    last_ack_age_ms: float | None = None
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
        write_timeout_s: a line that takes no byte for this long is blocked (see above).
        ack_timeout_s: a frame not acknowledged for this long raises the controller-silent
            alarm, once acknowledgements have been seen (or always with ``require_acks``); None
            turns the alarm off (a controller that does not acknowledge every frame).
        require_acks: the controller is known to acknowledge: alarm even before its first ack.
        on_event: ``f(kind, info)`` called on the link thread: "connected", "disconnected",
            "sent" (every frame: seq, type, flags, dy_um, t_us, latency_ms), "ack", "blocked",
            "unblocked", "controller_silent", "controller_answering".
        opener: ``f(port, baud, write_timeout) -> serial-like`` (tests, other transports).
        keep_latencies: number of latency samples kept for the percentiles.
    """

    def __init__(self, port: str, baud: int = 115200, framing: str = "binary",
                 safety: SafetyParams = SafetyParams(), queue_size: int = 256, reconnect_s: float = 0.2,
                 write_timeout_s: float = 0.05, on_event: EventFn | None = None, opener=None,
                 keep_latencies: int = 20000, ack_timeout_s: float | None = 0.3, require_acks: bool = False) -> None:
        if framing not in ("binary", "ascii"):
            raise ValueError(f"unknown framing {framing!r}")
        if ack_timeout_s is not None and ack_timeout_s <= 0:
            raise ValueError("ack_timeout_s must be positive (or None: no controller-silent alarm)")
        self.port, self.baud, self.framing = port, int(baud), framing
        self.gate = SafetyGate(safety)
        self.safety = safety
        self.reconnect_s = reconnect_s
        self.write_timeout_s = write_timeout_s
        self.ack_timeout_s = float(ack_timeout_s) if ack_timeout_s is not None else None
        self.require_acks = bool(require_acks)
        self.on_event = on_event
        self._opener = opener or _default_opener
        self._q: queue.Queue[Measurement] = queue.Queue(maxsize=max(1, queue_size))
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ser = None
        self._fd: int | None = None
        self._seq = 0
        self._t0 = time.perf_counter()
        self._active = False
        self._last_measure_t: float | None = None
        self._last_send_t = 0.0
        self._decoder = StreamDecoder(framing)
        self._lock = threading.Lock()          # link thread <-> stats readers
        self._submit_lock = threading.Lock()   # submitters only (never taken by the link thread)
        self._dropped_q = 0
        self._s = LinkStats(port=port, framing=framing)
        self._lat: deque[float] = deque(maxlen=keep_latencies)
        self._sent_times: deque[float] = deque(maxlen=4096)
        self._next_open = 0.0
        self._tx_rest = b""                    # unsent tail of a frame cut by a blocked line
        self._tx_info: tuple | None = None
        self._last_off_us: int | None = None   # unwrapped t_us of the newest type-1 frame sent
        self._unacked: deque[tuple[int, float]] = deque()  # (seq, send time) not acknowledged yet
        self._acks_seen = False
        self._last_ack_t: float | None = None
        self._silent_since: float | None = None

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
        """Queue a measurement; never blocks (no lock shared with the link thread). False when
        an older one had to be dropped."""
        self._last_measure_t = time.perf_counter()  # one attribute store: atomic
        try:
            self._q.put_nowait(m)
            return True
        except queue.Full:
            try:
                self._q.get_nowait()
            except queue.Empty:
                pass
            with self._submit_lock:
                self._dropped_q += 1
            try:
                self._q.put_nowait(m)
            except queue.Full:
                pass
            return False

    def stats(self, with_latencies: bool = False) -> LinkStats:
        """A snapshot of the counters (latency percentiles over the kept samples)."""
        now = time.perf_counter()
        with self._lock:
            s = LinkStats(**{k: v for k, v in self._s.__dict__.items() if k != "latencies_ms"})
            lat = list(self._lat)
            sent_times = list(self._sent_times)
            last_ack = self._last_ack_t
        s.dropped_queue = self._dropped_q
        s.frames_per_s = float(sum(1 for t in sent_times if now - t <= 1.0))
        s.last_ack_age_ms = (now - last_ack) * 1e3 if last_ack is not None else None
        if lat:
            a = np.asarray(lat)
            s.latency_p50_ms = float(np.percentile(a, 50))
            s.latency_p99_ms = float(np.percentile(a, 99))
            s.latency_max_ms = float(a.max())
            if with_latencies:
                s.latencies_ms = a.tolist()
        return s

    @property
    def pending(self) -> int:
        """Measurements waiting to be sent."""
        return self._q.qsize()

    @property
    def connected(self) -> bool:
        return self._s.connected

    # ------------------------------------------------------------------ link thread: port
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
        self._fd = nonblocking_fd(self._ser)  # None: URL handlers, test doubles (ser.write)
        self._decoder = StreamDecoder(self.framing)
        self._tx_rest, self._tx_info = b"", None
        self._unacked.clear()
        with self._lock:
            was = self._s.disconnects > 0
            self._s.connected = True
            self._s.line_blocked = False
            if was:
                self._s.reconnects += 1
        self._emit("connected", {"port": self.port, "reconnect": was})
        return True

    def _close(self, why: str, report: bool = True) -> None:
        ser, self._ser, self._fd = self._ser, None, None
        self._tx_rest, self._tx_info = b"", None
        self._unacked.clear()  # acknowledgements in flight are lost with the port: not counted
        self._silent_since = None
        if ser is not None:
            try:
                ser.close()
            except Exception:  # noqa: BLE001
                pass
        with self._lock:
            was = self._s.connected
            self._s.connected = False
            self._s.controller_silent = False
            self._s.line_blocked = False
            if report and was:
                self._s.disconnects += 1
                self._s.last_error = why
        if report and was:
            self._emit("disconnected", {"port": self.port, "error": why})

    def _push(self, data: bytes, deadline: float) -> int:
        """Write as much of ``data`` as the line takes before ``deadline``; bytes written.
        Raises ``core.link.serial_io.PortLost`` (or the opener's exception) when the port failed."""
        return write_within(self._ser, self._fd, data, deadline, self._stop)

    def _writable(self, timeout: float) -> bool:
        """Room on the line within ``timeout`` s (finishing a cut frame first)."""
        deadline = time.perf_counter() + timeout
        if self._tx_rest:
            n = self._push(self._tx_rest, deadline)
            self._tx_rest = self._tx_rest[n:]
            if self._tx_rest:
                return False
            info, self._tx_info = self._tx_info, None
            if info is not None:
                self._account(*info)
        if self._fd is None:
            return True
        return wait_writable(self._fd, deadline, self._stop)

    def _set_blocked(self, blocked: bool) -> None:
        with self._lock:
            was = self._s.line_blocked
            self._s.line_blocked = blocked
            if blocked and not was:
                self._s.blocked_episodes += 1
                self._s.last_error = (f"{self.port} takes no data (the far end does not read, or flow control "
                                      "holds the line)")
        if blocked != was:
            self._emit("blocked" if blocked else "unblocked", {"port": self.port})

    def _t_us_raw(self, t: float) -> int:
        """Microseconds since the stream start, not wrapped (the frame field wraps at 2^32)."""
        return int(max(0.0, (t - self._t0) * 1e6))

    # ------------------------------------------------------------------ link thread: frames
    def _send(self, f: OffsetFrame, kind: str, t_capture: float | None, index: int = -1,
              t_raw: int | None = None) -> bool:
        """Write one frame (sequence number assigned here). False when nothing went out."""
        seq = self._seq
        f = OffsetFrame(f.type, seq, f.t_us & 0xFFFFFFFF, f.dy_um, f.dz_um, f.quality, f.flags)
        data = encode(f, self.framing)
        try:
            n = self._push(data, time.perf_counter() + self.write_timeout_s)
        except Exception as exc:  # noqa: BLE001 - SerialException, OSError: the port failed
            with self._lock:
                self._s.write_errors += 1
            self._seq = (self._seq + 1) & 0xFFFF  # it may have partly reached the wire
            self._close(f"write failed on {self.port}: {exc}")
            return False
        if n <= 0:
            self._set_blocked(True)
            return False
        self._seq = (seq + 1) & 0xFFFF
        if f.type == TYPE_OFFSET and t_raw is not None:
            self._last_off_us = t_raw if self._last_off_us is None else max(self._last_off_us, t_raw)
        info = (f, kind, t_capture, index)
        if n < len(data):  # cut by a blocked line: completed before anything else is sent
            self._tx_rest, self._tx_info = data[n:], info
            self._set_blocked(True)
            return True
        self._account(*info)
        return True

    def _account(self, f: OffsetFrame, kind: str, t_capture: float | None, index: int) -> None:
        t_done = time.perf_counter()
        self._last_send_t = t_done
        self._set_blocked(False)
        lat = (t_done - t_capture) * 1e3 if t_capture is not None else None
        if self._acks_seen or self.require_acks:
            self._unacked.append((f.seq, t_done))
            if len(self._unacked) > 60000:  # silent for minutes: keep the memory bounded
                self._unacked.popleft()
                with self._lock:
                    self._s.unacknowledged += 1
        with self._lock:
            s = self._s
            s.sent += 1
            s.last_seq = f.seq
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
            if lat is not None and kind in ("valid", "clamped", "hold", "stale"):
                self._lat.append(lat)
            self._sent_times.append(t_done)
        self._emit("sent", {"seq": f.seq, "type": f.type, "kind": kind, "flags": f.flags, "dy_um": f.dy_um,
                            "dz_um": f.dz_um, "quality": f.quality, "t_us": f.t_us, "index": index,
                            "latency_ms": lat})

    def _send_measurement(self, m: Measurement) -> bool:
        """Gate and send one measurement when the line has room (its age judged then)."""
        if not self._writable(self.write_timeout_s):
            if self._ser is not None:
                self._set_blocked(True)
                with self._lock:
                    self._s.dropped_blocked += 1
            return False
        now = time.perf_counter()
        t_raw = self._t_us_raw(m.t_capture)
        saved = (self.gate.last_valid_dy_mm, self.gate.last_valid_t)
        if self._last_off_us is not None and t_raw < self._last_off_us:
            # captured before a frame already sent (out of order): never sent as fresh, and
            # stamped with the newest capture time sent (t_us never decreases)
            t_raw = self._last_off_us
            f, kind = self.gate.stale(m, t_raw), "stale"
        else:
            f, kind = self.gate.offset(m, now, t_raw)
        if not self._send(f, kind, m.t_capture, m.index, t_raw):
            self.gate.last_valid_dy_mm, self.gate.last_valid_t = saved  # it did not go out
            if self._ser is not None:
                with self._lock:
                    self._s.dropped_blocked += 1
            return False
        return True

    def _send_idle(self, now: float) -> None:
        """Heartbeat, or a watchdog hold while tracking and the pipeline is silent."""
        if not self._writable(0.0):  # full just now: skip this one (blocked is judged on measurements)
            self._last_send_t = now  # try again one period later
            return
        active, last = self._active, self._last_measure_t
        if active and last is not None and now - last > self.safety.watchdog_s:
            # t_us: the newest capture time sent so far (0 before the first measurement)
            t_raw = self._last_off_us if self._last_off_us is not None else 0
            self._send(self.gate.watchdog(t_raw & 0xFFFFFFFF), "watchdog", None, t_raw=t_raw)
        else:
            self._send(self.gate.heartbeat(self._t_us_raw(now) & 0xFFFFFFFF), "heartbeat", None)
        if self._ser is not None and self._last_send_t < now:
            self._last_send_t = now

    # ------------------------------------------------------------------ link thread: acks
    def _read_acks(self) -> None:
        try:
            n = self._ser.in_waiting
            data = self._ser.read(n) if n else b""
        except Exception as exc:  # noqa: BLE001
            self._close(f"read failed on {self.port}: {exc}")
            return
        if not data:
            return
        now = time.perf_counter()
        for f in self._decoder.feed(data):
            if f.type != TYPE_ACK:
                continue
            missed = self._match_ack(f.seq)
            self._acks_seen = True
            self._last_ack_t = now
            with self._lock:
                self._s.acks += 1
                self._s.last_ack_seq = f.seq
                self._s.last_applied_um = f.dy_um
                if f.flags & (ACK_CRC_ERROR | ACK_SEQ_GAP):
                    self._s.ack_status_errors += 1
            self._emit("ack", {"seq": f.seq, "applied_um": f.dy_um, "status": f.flags})
            if self._silent_since is not None:
                silent_ms = (now - self._silent_since) * 1e3
                self._silent_since = None
                with self._lock:
                    self._s.controller_silent = False
                    total = self._s.unacknowledged
                self._emit("controller_answering", {"port": self.port, "silent_ms": silent_ms,
                                                    "unacknowledged": missed, "total_unacknowledged": total,
                                                    "seq": f.seq})
        with self._lock:
            self._s.rx_crc_errors = self._decoder.crc_errors

    def _match_ack(self, seq: int) -> int:
        """Retire the frames up to the acknowledged one; the ones before it that no ack covered
        are counted as unacknowledged (their number is returned)."""
        u = self._unacked
        if not u:
            return 0
        k = (seq - u[0][0]) & 0xFFFF
        if k >= len(u) or u[k][0] != seq:
            return 0  # not a frame waiting here (e.g. sent before a reconnection)
        for _ in range(k + 1):
            u.popleft()
        if k:
            with self._lock:
                self._s.unacknowledged += k
        return k

    def _check_silence(self, now: float) -> None:
        if self._silent_since is not None or not self._unacked or self.ack_timeout_s is None:
            return
        if not (self._acks_seen or self.require_acks):
            return
        waited = now - self._unacked[0][1]
        if waited > self.ack_timeout_s:
            self._silent_since = self._unacked[0][1]
            with self._lock:
                self._s.controller_silent = True
                self._s.silences += 1
                self._s.last_error = (f"controller not answering: no acknowledgement for {waited * 1e3:.0f} ms "
                                      f"(alarm after {self.ack_timeout_s * 1e3:.0f} ms)")
                last_ack = self._s.last_ack_seq
            self._emit("controller_silent", {"port": self.port, "silent_ms": waited * 1e3, "last_ack_seq": last_ack,
                                             "waiting": len(self._unacked), "never_acked": not self._acks_seen})

    # ------------------------------------------------------------------ link thread: loop
    def _drop_all(self) -> int:
        n = 0
        try:
            while True:
                self._q.get_nowait()
                n += 1
        except queue.Empty:
            pass
        return n

    def _run(self) -> None:
        hb_period = 1.0 / max(0.1, self.safety.heartbeat_hz)
        while not self._stop.is_set():
            if self._ser is None and not self._open():
                # disconnected: drop what arrives (never sent late), wait for the next attempt
                n = self._drop_all()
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
            if m is not None:
                self._send_measurement(m)
                k = 0
                while self._ser is not None:  # drain a burst without waiting
                    try:
                        m = self._q.get_nowait()
                    except queue.Empty:
                        break
                    self._send_measurement(m)
                    k += 1
                    if k % 16 == 0 and self._ser is not None:
                        self._read_acks()
            else:
                now = time.perf_counter()
                if now - self._last_send_t >= hb_period:
                    self._send_idle(now)
            if self._ser is not None:
                self._read_acks()
            if self._ser is not None:
                self._check_silence(time.perf_counter())
        self._close("stopped", report=False)
