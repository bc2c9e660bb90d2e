"""Virtual robot controller at the far end of the offset link (a pty made by socat, or any port).

It does what the cell's controller would: reads protocol v1 frames (core.link.protocol) in the
chosen framing, checks every CRC / checksum and the sequence numbers (lost, repeated or out of
order), acknowledges each frame, and applies valid offsets to the virtual torch:

    correction += gain * dy    (limited to max_step_mm per offset; hold and watchdog frames
                                keep the correction; heartbeats only prove the link is alive)

With a scene that accepts ``set_torch_correction`` (core.sim.ktig.KtigScene) the simulated cell
closes the loop: the torch moves onto the seam and the measured deviation converges to zero.

Like the sensor side, it reopens its port when the port disappears and comes back, and it
counts everything (``stats()``). ``seqs`` optionally keeps every received sequence number (tests).
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from core.link.protocol import (ACK_CRC_ERROR, ACK_SEQ_GAP, ACK_UNKNOWN, TYPE_ACK, TYPE_HEARTBEAT, TYPE_OFFSET,
                                OffsetFrame, StreamDecoder, encode)
from core.link.serial_io import nonblocking_fd, read_some, write_some


@dataclass
class ControllerStats:
    connected: bool = False
    frames: int = 0
    offsets: int = 0
    valid: int = 0
    holds: int = 0
    watchdog: int = 0
    clamped: int = 0
    heartbeats: int = 0
    crc_errors: int = 0
    bad_frames: int = 0
    lost: int = 0            #: sequence numbers skipped
    repeated: int = 0        #: a sequence number seen again / out of order
    gaps: int = 0            #: number of discontinuities
    last_seq: int | None = None
    correction_mm: float = 0.0
    opens: int = 0
    last_error: str = ""
    last_dy_mm: float | None = None


def _open_serial(port: str, baud: int):
    import serial

    # the descriptor is used directly (non-blocking, select): acknowledgements wait in
    # ``_pending`` while the line is busy, and nothing ever spins or blocks on it
    return serial.Serial(port, baudrate=baud, timeout=0.02, write_timeout=0)


class VirtualController:
    """The controller simulator (see the module docstring).

    Args:
        port: the far end of the link (e.g. socat's second pty).
        framing: "binary" or "ascii" (must match the sensor).
        gain: fraction of each valid deviation applied.
        max_step_mm: largest correction change per offset.
        scene: object with ``set_torch_correction(mm)`` (the simulated cell), optional.
        ack: send an acknowledgement for every frame.
        keep_seqs: remember every sequence number received (memory grows; tests only).
        reconnect_s: period of reopen attempts.
        dump: keep every chunk read as (time.time(), bytes) in ``self.chunks`` (diagnosis).
    """

    def __init__(self, port: str, baud: int = 115200, framing: str = "binary", gain: float = 0.4,
                 max_step_mm: float = 0.1, scene=None, ack: bool = True, keep_seqs: bool = False,
                 reconnect_s: float = 0.1, opener=None, dump: bool = False) -> None:
        self.port, self.baud, self.framing = port, baud, framing
        self.gain, self.max_step_mm = gain, max_step_mm
        self.scene = scene
        self.ack = ack
        self.seqs: list[int] | None = [] if keep_seqs else None
        self.reconnect_s = reconnect_s
        self._opener = opener or _open_serial
        self._s = ControllerStats()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ser = None
        self._status = 0
        self._decoder = StreamDecoder(framing)
        self._pending = bytearray()
        self._fd: int | None = None
        self.acks_dropped = 0
        self.chunks: list[tuple[float, bytes]] | None = [] if dump else None

    def start(self) -> "VirtualController":
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name=f"virtual-controller {self.port}", daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> bool:
        self._stop.set()
        t = self._thread
        if t is not None:
            t.join(timeout)
            if t.is_alive():
                return False
        self._thread = None
        self._close()
        return True

    def stats(self) -> ControllerStats:
        with self._lock:
            return ControllerStats(**self._s.__dict__)

    @property
    def correction_mm(self) -> float:
        with self._lock:
            return self._s.correction_mm

    # ------------------------------------------------------------------ thread
    def _close(self) -> None:
        self._pending = bytearray()
        ser, self._ser, self._fd = self._ser, None, None
        if ser is not None:
            try:
                ser.close()
            except Exception:  # noqa: BLE001
                pass
        with self._lock:
            self._s.connected = False

    def _run(self) -> None:
        while not self._stop.is_set():
            if self._ser is None:
                try:
                    self._ser = self._opener(self.port, self.baud)
                    self._fd = nonblocking_fd(self._ser)  # None: test doubles (ser.read/write)
                    self._decoder = StreamDecoder(self.framing)
                    with self._lock:
                        self._s.connected = True
                        self._s.opens += 1
                except Exception as exc:  # noqa: BLE001
                    with self._lock:
                        self._s.last_error = str(exc)
                    self._stop.wait(self.reconnect_s)
                    continue
            try:
                data = self._read()
            except Exception as exc:  # noqa: BLE001 - the port vanished
                with self._lock:
                    self._s.last_error = str(exc)
                self._close()
                self._stop.wait(self.reconnect_s)
                continue
            if not data:
                self._flush_acks()
                continue
            if self.chunks is not None:
                self.chunks.append((time.time(), bytes(data)))
            crc_before = self._decoder.crc_errors
            frames = self._decoder.feed(data)
            with self._lock:
                self._s.crc_errors = self._decoder.crc_errors
                self._s.bad_frames = self._decoder.bad_frames
            if self._decoder.crc_errors > crc_before:
                self._status |= ACK_CRC_ERROR
            acks = []
            for f in frames:
                self._handle(f)
                if self.ack and f.type != TYPE_ACK:
                    acks.append(encode(OffsetFrame(TYPE_ACK, f.seq, 0, int(round(self.correction_mm * 1000)), 0, 0,
                                                   self._status), self.framing))
                    self._status = 0
            if acks:
                if len(self._pending) > 65536:  # the sensor is not reading: drop whole acks
                    self.acks_dropped += len(acks)
                else:
                    self._pending += b"".join(acks)
            self._flush_acks()

    def _read(self) -> bytes:
        """What arrived within 20 ms (waiting also for room to send pending acknowledgements).
        Raises ``core.link.serial_io.PortLost`` when the port vanished."""
        fd = self._fd
        if fd is None:
            return self._ser.read(max(1, self._ser.in_waiting))
        return read_some(fd, 0.02, want_write=bool(self._pending))

    def _flush_acks(self) -> None:
        """Write what the line takes of the waiting acknowledgements (never blocks, never spins:
        a full line leaves them in ``_pending`` for the next round)."""
        if not self._pending or self._ser is None:
            return
        try:
            n = write_some(self._ser, self._fd, bytes(self._pending))
            del self._pending[:n]
        except Exception as exc:  # noqa: BLE001 - PortLost, or a test double's failure
            with self._lock:
                self._s.last_error = str(exc)
            self._close()

    def _handle(self, f: OffsetFrame) -> None:
        with self._lock:
            s = self._s
            s.frames += 1
            if self.seqs is not None:
                self.seqs.append(f.seq)
            if s.last_seq is not None:
                expected = (s.last_seq + 1) & 0xFFFF
                if f.seq != expected:
                    ahead = (f.seq - expected) & 0xFFFF
                    if ahead < 0x8000:
                        s.lost += ahead
                        s.gaps += 1
                        self._status |= ACK_SEQ_GAP
                    else:
                        s.repeated += 1
                        self._status |= ACK_SEQ_GAP
            s.last_seq = f.seq
            if f.type == TYPE_HEARTBEAT:
                s.heartbeats += 1
                return
            if f.type != TYPE_OFFSET:
                self._status |= ACK_UNKNOWN
                return
            s.offsets += 1
            if f.flags & 0x08:
                s.watchdog += 1
            if f.flags & 0x04:
                s.clamped += 1
            if not (f.flags & 0x01) or (f.flags & 0x02):
                s.holds += 1
                s.last_dy_mm = None
                return
            s.valid += 1
            dy = f.dy_um / 1000.0
            s.last_dy_mm = dy
            step = max(-self.max_step_mm, min(self.max_step_mm, self.gain * dy))
            s.correction_mm += step
            corr = s.correction_mm
        if self.scene is not None and hasattr(self.scene, "set_torch_correction"):
            self.scene.set_torch_correction(corr)


def wait_for(predicate, timeout: float = 5.0, period: float = 0.01) -> bool:
    """Poll ``predicate()`` until true or ``timeout`` s (test and demo helper)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(period)
    return bool(predicate())


class PtyPair:
    """A connected pair of pseudo-terminals made by ``socat`` (the virtual serial cable).

        with PtyPair() as (sensor_end, controller_end): ...

    ``restart()`` brings the pair back on the same paths after ``kill()`` (a cable pulled and
    plugged back in).
    """

    def __init__(self, folder: str | None = None) -> None:
        import shutil
        import tempfile
        from pathlib import Path

        from core.errors import InputError

        if shutil.which("socat") is None:
            raise InputError("socat is not installed; it makes the virtual serial cable of the simulated "
                             "controller (apt-get install socat), or give a real --port.")
        self._own_dir = folder is None
        self.dir = Path(folder or tempfile.mkdtemp(prefix="weldscope-pty-"))
        self.a, self.b = str(self.dir / "sensor"), str(self.dir / "controller")
        self.proc = None
        self.restart()

    def restart(self, timeout: float = 5.0) -> None:
        import os
        import subprocess

        from core.errors import InputError

        self.kill()
        for p in (self.a, self.b):
            if os.path.lexists(p):
                os.unlink(p)
        self.proc = subprocess.Popen(["socat", f"pty,raw,echo=0,link={self.a}", f"pty,raw,echo=0,link={self.b}"],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if not wait_for(lambda: os.path.exists(self.a) and os.path.exists(self.b), timeout):
            self.kill()
            raise InputError("socat did not create the virtual serial pair")

    def kill(self) -> None:
        if self.proc is not None:
            self.proc.terminate()
            try:
                self.proc.wait(3)
            except Exception:  # noqa: BLE001
                self.proc.kill()
            self.proc = None

    def close(self) -> None:
        import shutil

        self.kill()
        if self._own_dir:
            shutil.rmtree(self.dir, ignore_errors=True)

    def __enter__(self) -> tuple[str, str]:
        return self.a, self.b

    def __exit__(self, *exc) -> None:
        self.close()


def main(argv: list[str] | None = None) -> int:
    """``python -m core.sim.controller PORT [--framing F] [--seconds S] [--dump FILE]``: a stand-alone
    simulated controller on a port (e.g. one end of a socat pty pair), acknowledging every frame;
    prints its counters as JSON when it ends (after S seconds, Ctrl-C or SIGTERM). ``--dump``
    pickles every chunk read as [(time, bytes), ...] for offline decoding."""
    import argparse
    import json
    import pickle
    import signal

    ap = argparse.ArgumentParser(prog="python -m core.sim.controller", description=main.__doc__.splitlines()[0])
    ap.add_argument("port")
    ap.add_argument("--framing", choices=("binary", "ascii"), default="binary")
    ap.add_argument("--baud", type=int, default=115200)
    ap.add_argument("--seconds", type=float, default=3600.0)
    ap.add_argument("--dump", help="pickle file for the received chunks")
    a = ap.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    ctl = VirtualController(a.port, a.baud, a.framing, dump=bool(a.dump)).start()
    try:
        stop.wait(a.seconds)
    except KeyboardInterrupt:
        pass
    ctl.stop()
    if a.dump:
        with open(a.dump, "wb") as fh:
            pickle.dump(ctl.chunks or [], fh)
    print(json.dumps({**ctl.stats().__dict__, "acks_dropped": ctl.acks_dropped}, indent=2))
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
