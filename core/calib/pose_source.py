"""Reading the robot flange pose from a controller: a small line protocol over serial (or any stream).

This is separate from the seam-offset link in ``core/link`` (that one streams corrections to
the controller); this module only asks "where is the flange now?" while calibrating.

Protocol (ASCII, one line per message, ``\\n`` terminated; ``\\r\\n`` accepted):

=====================  ======================================================================
sensor -> controller   controller -> sensor
=====================  ======================================================================
``POSE?``              ``POSE,x,y,z,a,b,c`` (Euler formats) or ``POSE,x,y,z,a,b,c,d`` (quaternion
                       formats): the current flange pose, mm and degrees, in the pose format
                       both sides are configured for (``core.calib.robot_poses.POSE_FORMATS``)
``FMT?``               ``FMT,<format>`` e.g. ``FMT,kuka-abc`` (optional; lets the sensor check)
anything else          ``ERR,<text>``
=====================  ======================================================================

A controller that cannot answer (busy, moving) replies ``ERR,<reason>``; the sensor shows the
reason. No reply within the timeout (default 1 s) is reported as such, with the port named.

``query_pose(stream, fmt)`` works with any object offering ``write(bytes)`` and
``readline() -> bytes`` (a ``serial.Serial`` opened with a timeout, or ``LoopbackStream`` for an
in-process controller such as the simulator's).
"""
from __future__ import annotations

import time
from typing import Callable, Protocol

import numpy as np

from core.calib.robot_poses import POSE_FORMATS, check_format, format_pose, n_values, pose_to_T
from core.errors import InputError

REQUEST = "POSE?"
FORMAT_REQUEST = "FMT?"
DEFAULT_TIMEOUT_S = 1.0


class PoseStream(Protocol):
    def write(self, data: bytes) -> int | None: ...

    def readline(self) -> bytes: ...


def format_pose_reply(T_base_flange: np.ndarray, fmt: str) -> str:
    """The controller's answer line (without newline) for a flange pose."""
    return "POSE," + format_pose(T_base_flange, fmt, decimals=6)


def parse_pose_reply(line: str, fmt: str, where: str = "controller") -> np.ndarray:
    """``T_base_flange`` (4x4 mm) from a ``POSE,...`` line; InputError for ``ERR`` or a malformed line."""
    check_format(fmt)
    text = line.strip()
    if not text:
        raise InputError(f"{where}: no answer to {REQUEST}.")
    head, _, rest = text.partition(",")
    head = head.strip().upper()
    if head == "ERR":
        raise InputError(f"{where} refused the pose request: {rest.strip() or 'no reason given'}.")
    if head != "POSE":
        raise InputError(f"{where}: unexpected answer '{text[:60]}' (expected POSE,x,y,z,...).")
    parts = [p.strip() for p in rest.split(",") if p.strip() != ""]
    need = n_values(fmt)
    if len(parts) != need:
        other = [f for f in POSE_FORMATS if n_values(f) == len(parts)]
        hint = f" It looks like a {other[0]}-type pose; check the pose format setting." if other else ""
        raise InputError(f"{where}: the pose has {len(parts)} numbers but the {fmt} format needs {need}.{hint}")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise InputError(f"{where}: the pose '{rest[:60]}' contains a value that is not a number.") from None
    return pose_to_T(vals, fmt, where)


def _exchange(stream: PoseStream, request: str, where: str, timeout_s: float) -> str:
    stream.write((request + "\n").encode("ascii"))
    deadline = time.monotonic() + timeout_s
    while True:
        raw = stream.readline()
        if raw:
            return raw.decode("ascii", errors="replace")
        if time.monotonic() >= deadline:
            raise InputError(
                f"{where}: no answer to {request} within {timeout_s:.1f} s. Check the cable and port, that the "
                "controller program answering pose requests is running, and the baud rate."
            )


def query_pose(stream: PoseStream, fmt: str, where: str = "controller", timeout_s: float = DEFAULT_TIMEOUT_S) -> np.ndarray:
    """Ask the controller for the current flange pose; returns ``T_base_flange`` (4x4, mm)."""
    return parse_pose_reply(_exchange(stream, REQUEST, where, timeout_s), fmt, where)


def query_format(stream: PoseStream, where: str = "controller", timeout_s: float = DEFAULT_TIMEOUT_S) -> str:
    """Ask the controller which pose format it sends (``FMT?``)."""
    line = _exchange(stream, FORMAT_REQUEST, where, timeout_s).strip()
    head, _, rest = line.partition(",")
    if head.strip().upper() != "FMT" or rest.strip() not in POSE_FORMATS:
        raise InputError(f"{where}: unexpected answer '{line[:60]}' to {FORMAT_REQUEST}.")
    return rest.strip()


class LoopbackStream:
    """An in-process stream whose other end is a handler ``line -> reply line`` (no newline)."""

    def __init__(self, handler: Callable[[str], str]) -> None:
        self._handler = handler
        self._pending: list[bytes] = []
        self._buf = b""

    def write(self, data: bytes) -> int:
        self._buf += data
        while b"\n" in self._buf:
            line, self._buf = self._buf.split(b"\n", 1)
            self._pending.append((self._handler(line.decode("ascii", errors="replace").strip()) + "\n").encode("ascii"))
        return len(data)

    def readline(self) -> bytes:
        return self._pending.pop(0) if self._pending else b""


class SerialPoseSource:
    """Flange poses from a controller on a serial port (pyserial), as a context manager.

        with SerialPoseSource("/dev/ttyUSB0", 115200, "kuka-abc") as src:
            T = src.read_pose()
    """

    def __init__(self, port: str, baud: int = 115200, fmt: str = "kuka-abc", timeout_s: float = DEFAULT_TIMEOUT_S) -> None:
        self.port, self.baud, self.fmt, self.timeout_s = port, int(baud), check_format(fmt), float(timeout_s)
        self._serial = None

    def open(self) -> "SerialPoseSource":
        import serial  # pyserial

        try:
            self._serial = serial.Serial(self.port, self.baud, timeout=min(0.1, self.timeout_s))
        except (serial.SerialException, OSError, ValueError) as exc:
            raise InputError(
                f"Cannot open the robot port {self.port} at {self.baud} baud: {exc}. Check the port name, that no "
                "other program holds it, and your permission to use it."
            ) from None
        self._serial.reset_input_buffer()
        return self

    def read_pose(self) -> np.ndarray:
        if self._serial is None:
            self.open()
        return query_pose(self._serial, self.fmt, where=f"robot on {self.port}", timeout_s=self.timeout_s)

    def close(self) -> None:
        if self._serial is not None:
            self._serial.close()
            self._serial = None

    def __enter__(self) -> "SerialPoseSource":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()
