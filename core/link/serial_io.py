"""Non-blocking writes (and reads) on a serial port's file descriptor, shared by both ends of the
offset link: the sensor's ``core.link.serial_link.SerialLink`` and the simulated controller
``core.sim.controller.VirtualController``.

    fd = nonblocking_fd(ser)                  # the descriptor, switched to non-blocking; None if none
    n = write_some(ser, fd, data)             # one attempt: bytes the line took now (0: full)
    n = write_within(ser, fd, data, deadline) # partial writes continued until done or the deadline
    data = read_some(fd, 0.02)                # what arrived within 20 ms (b"" if nothing)

* Writes go straight to the descriptor (``os.write``), ``select`` waits for room in steps of at
  most 50 ms (so a stop request is seen within 50 ms). pyserial's ``write`` is used only for
  ports without a descriptor (URL handlers, test doubles); with a write timeout it raises
  "Write timeout" even after writing every byte when the thread was descheduled past the
  timeout (see core/link/serial_link.py).
* A full line is not an error: ``write_within`` returns the bytes written by the deadline (fewer
  than asked: the line is *blocked*, the caller decides), ``write_some`` returns 0.
* A port that failed (the device or the pty's far end vanished, pyserial's ``SerialException``)
  raises :class:`PortLost`, an ``OSError`` whose text is the system's (e.g. "[Errno 5]
  Input/output error") so the callers' messages ("write failed on /dev/ttyUSB0: ...") read as
  before. EAGAIN / EWOULDBLOCK / EINTR mean "try again", never a lost port. A read that reports
  data and returns none is a lost port too ("the port reports data but returned none
  (disconnected)").

Time: ``deadline`` is a ``time.perf_counter()`` value in seconds; timeouts are seconds.
"""
from __future__ import annotations

import errno
import os
import select
import threading
import time

RETRY_ERRNO = (errno.EAGAIN, errno.EWOULDBLOCK, errno.EINTR)
WAIT_STEP_S = 0.05  #: longest single select: a stop request is seen within this


class PortLost(OSError):
    """The port failed or vanished (not a full line). Same errno and text as the system's
    error it translates (``__cause__`` is that error)."""


def _lost(exc: OSError) -> PortLost:
    if isinstance(exc, PortLost):
        return exc
    if exc.errno is not None and exc.strerror is not None:
        if exc.filename is not None:
            lost = PortLost(exc.errno, exc.strerror, exc.filename)
        else:
            lost = PortLost(exc.errno, exc.strerror)
    else:
        lost = PortLost(*exc.args)  # e.g. SerialException("device reports readiness ...")
    lost.__cause__ = exc
    return lost


def nonblocking_fd(ser) -> int | None:
    """The port's file descriptor switched to non-blocking, or None when it has none (pyserial
    URL handlers, test doubles): then the callers use ``ser.write`` / ``ser.read``."""
    try:
        fd = ser.fileno()
        if isinstance(fd, int) and fd >= 0:
            os.set_blocking(fd, False)
            return fd
    except Exception:  # noqa: BLE001 - not a file descriptor
        pass
    return None


def write_some(ser, fd: int | None, data: bytes) -> int:
    """One write attempt, never waiting: the number of bytes the line took (0 when it is full).
    Without a descriptor: ``ser.write(data)`` (None from it counts as everything written).
    Raises :class:`PortLost` when the port failed."""
    try:
        if fd is None:
            n = ser.write(data)
            return len(data) if n is None else int(n)
        return os.write(fd, data)
    except OSError as exc:  # SerialException is an OSError too
        if fd is not None and exc.errno in RETRY_ERRNO:
            return 0
        raise _lost(exc) from exc


def wait_writable(fd: int, deadline: float, stop: threading.Event | None = None) -> bool:
    """True as soon as the line has room for a byte; False at ``deadline`` (perf_counter s) or on
    ``stop``. Checks once even when the deadline has passed."""
    while True:
        _, w, _ = select.select([], [fd], [], max(0.0, min(deadline - time.perf_counter(), WAIT_STEP_S)))
        if w:
            return True
        if time.perf_counter() >= deadline or (stop is not None and stop.is_set()):
            return False


def write_within(ser, fd: int | None, data: bytes, deadline: float, stop: threading.Event | None = None) -> int:
    """Write as much of ``data`` as the line takes before ``deadline`` (perf_counter s), partial
    writes continued; the number of bytes written (``len(data)``: complete; fewer: the line took
    nothing more until the deadline or ``stop``). Without a descriptor: one ``ser.write``.
    Raises :class:`PortLost` when the port failed (bytes already written are then lost with it)."""
    if fd is None:
        return write_some(ser, None, data)
    done, size = 0, len(data)
    while True:  # (os.write inlined: this is every frame's path, keep it as short as it was)
        try:
            n = os.write(fd, memoryview(data)[done:] if done else data)
        except OSError as exc:
            if exc.errno not in RETRY_ERRNO:
                raise _lost(exc) from exc
            n = 0
        done += n
        if done >= size:
            return done
        if n:
            continue
        if time.perf_counter() >= deadline or (stop is not None and stop.is_set()):
            return done
        if not wait_writable(fd, deadline, stop):
            return done


def read_some(fd: int, timeout: float, want_write: bool = False) -> bytes:
    """What arrived within ``timeout`` s (one ``os.read`` of up to 64 KiB; b"" if nothing). With
    ``want_write`` it also returns (with b"") as soon as the line has room to write. Raises
    :class:`PortLost` when the port failed or reports data but returns none (disconnected)."""
    r, _, _ = select.select([fd], [fd] if want_write else [], [], timeout)
    if not r:
        return b""
    try:
        data = os.read(fd, 65536)
    except OSError as exc:
        if exc.errno in RETRY_ERRNO:
            return b""
        raise _lost(exc) from exc
    if not data:
        raise PortLost(errno.EIO, "the port reports data but returned none (disconnected)")
    return data
