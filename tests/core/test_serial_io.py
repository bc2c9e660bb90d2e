"""The shared serial write/read helpers (core.link.serial_io) on real pty pairs (socat): a frame
far larger than the line's buffers completes through partial writes, a full line is not an
error, and a port lost in the middle of a write raises PortLost (with the system's text), not
a raw OSError."""
from __future__ import annotations

import errno
import os
import threading
import time

import pytest
import serial

from core.link.serial_io import PortLost, nonblocking_fd, read_some, write_some, write_within
from core.sim.controller import wait_for


def _open(path: str) -> tuple[serial.Serial, int]:
    ser = serial.Serial(path, timeout=0, write_timeout=0)
    fd = nonblocking_fd(ser)
    assert isinstance(fd, int) and not os.get_blocking(fd)
    return ser, fd


def test_a_large_frame_completes_through_partial_writes(pty_pair, monkeypatch):
    a, b, _ = pty_pair
    ser, fd = _open(a)
    far = serial.Serial(b, timeout=0)
    data = os.urandom(1 << 20)  # 1 MiB: ~30x what the pty pair buffers
    calls: list[tuple[int, int]] = []
    real_write = os.write

    def counting_write(f, buf):
        n = real_write(f, buf)
        calls.append((len(buf), n))
        return n

    got = bytearray()
    stop = threading.Event()

    def slow_reader() -> None:  # the far end reads in small bites, with pauses
        while not stop.is_set() and len(got) < len(data):
            got.extend(far.read(8192))
            time.sleep(0.002)

    th = threading.Thread(target=slow_reader)
    try:
        monkeypatch.setattr(os, "write", counting_write)
        th.start()
        n = write_within(ser, fd, data, time.perf_counter() + 30.0)
        monkeypatch.undo()
        assert n == len(data)
        assert wait_for(lambda: len(got) >= len(data), 10)
        assert bytes(got) == data  # every byte once, in order
        partial = [c for c in calls if c[1] < c[0]]
        assert len(partial) >= 5, calls[:10]  # the line really cut it: partial writes were continued
        assert sum(n for _, n in calls) == len(data)
    finally:
        stop.set()
        th.join(5)
        ser.close()
        far.close()


def test_a_full_line_is_blocked_not_lost(pty_pair):
    a, b, _ = pty_pair
    ser, fd = _open(a)
    far = serial.Serial(b, timeout=0)  # open, never read
    try:
        data = os.urandom(1 << 20)
        t = time.perf_counter()
        n = write_within(ser, fd, data, t + 0.3)
        took = time.perf_counter() - t
        assert 0 < n < len(data)  # what the buffers took, then nothing more
        assert 0.29 <= took < 0.3 + 0.5  # it waited until the deadline, not much longer (loaded machine)
        assert write_some(ser, fd, b"x" * 64) == 0  # one attempt on a full line: 0, no error
        # a stop request ends the wait within a wait step
        stop = threading.Event()
        threading.Timer(0.1, stop.set).start()
        t = time.perf_counter()
        assert write_within(ser, fd, data, t + 10.0, stop) == 0
        assert time.perf_counter() - t < 2.0
        # the far end reads: the line takes data again (a blocked line stays usable)
        drained = bytearray()
        reading = threading.Event()

        def drain() -> None:
            while not reading.is_set():
                drained.extend(far.read(65536))
                time.sleep(0.001)

        th = threading.Thread(target=drain)
        th.start()
        try:
            assert write_within(ser, fd, b"y" * 24, time.perf_counter() + 5.0) == 24
            assert wait_for(lambda: len(drained) == n + 24, 5)
            assert bytes(drained) == data[:n] + b"y" * 24  # the cut frame's head, then the new bytes
        finally:
            reading.set()
            th.join(5)
    finally:
        ser.close()
        far.close()


def test_the_port_lost_mid_write_raises_port_lost(pty_pair):
    a, b, proc = pty_pair
    ser, fd = _open(a)
    far = serial.Serial(b, timeout=0)  # never read: the large write waits for room
    data = os.urandom(4 << 20)
    killer = threading.Timer(0.3, proc.terminate)  # the cable (socat) goes away mid-write
    killer.start()
    t = time.perf_counter()
    try:
        with pytest.raises(PortLost) as info:
            write_within(ser, fd, data, t + 20.0)
        took = time.perf_counter() - t
        exc = info.value
        assert type(exc) is PortLost and isinstance(exc, OSError)
        assert exc.errno == errno.EIO and str(exc) == "[Errno 5] Input/output error"
        assert isinstance(exc.__cause__, OSError) and not isinstance(exc.__cause__, PortLost)
        assert 0.25 <= took < 5.0  # raised when the port went, not at the deadline
        with pytest.raises(PortLost):  # reads on the dead port say so too
            read_some(fd, 0.5)
        with pytest.raises(PortLost):
            write_some(ser, fd, b"z")
    finally:
        killer.join()
        ser.close()
        far.close()


def test_read_some_returns_what_arrived_and_nothing_when_idle(pty_pair):
    a, b, _ = pty_pair
    ser, fd = _open(a)
    far = serial.Serial(b, timeout=0)
    try:
        t = time.perf_counter()
        assert read_some(fd, 0.05) == b""
        assert time.perf_counter() - t >= 0.045
        far.write(b"\xaa\x55hello")
        assert wait_for(lambda: ser.in_waiting >= 7, 5)
        assert read_some(fd, 1.0) == b"\xaa\x55hello"
        # with want_write it comes back as soon as there is room to write (empty line: at once)
        t = time.perf_counter()
        assert read_some(fd, 1.0, want_write=True) == b""
        assert time.perf_counter() - t < 0.5
    finally:
        ser.close()
        far.close()


class _Double:
    """A port without a descriptor (pyserial URL handlers, test doubles)."""

    def __init__(self, result=None, exc: Exception | None = None) -> None:
        self.result, self.exc, self.written = result, exc, b""

    def fileno(self):
        raise serial.SerialException("no descriptor")

    def write(self, data):
        if self.exc is not None:
            raise self.exc
        self.written += bytes(data)
        return self.result


def test_ports_without_a_descriptor_use_their_write():
    assert nonblocking_fd(_Double()) is None
    d = _Double(result=None)  # None from write: everything written
    assert write_within(d, None, b"abc", time.perf_counter() + 0.1) == 3 and d.written == b"abc"
    assert write_some(_Double(result=2), None, b"abcd") == 2
    msg = "device reports readiness to read but returned no data (device disconnected?)"
    with pytest.raises(PortLost) as info:  # pyserial's SerialException is a lost port, same text
        write_some(_Double(exc=serial.SerialException(msg)), None, b"abc")
    assert str(info.value) == msg
    with pytest.raises(ValueError):  # a programming error is not dressed up as a lost port
        write_some(_Double(exc=ValueError("bug")), None, b"abc")
