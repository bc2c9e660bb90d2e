"""Weldscope offset protocol v1: frames from the sensor to the controller, and acknowledgements.

Specified in docs/offset-protocol.md. Two framings, selectable:

**binary**, 24 bytes, little-endian::

    off size field
     0   2   sync      0xAA 0x55
     2   1   version   1
     3   1   type      1 = offset, 2 = heartbeat, 0x81 = ack (controller -> sensor)
     4   2   seq       u16, +1 per frame sent (offsets and heartbeats share it), wraps 65535 -> 0
     6   4   t_us      u32, capture time of the frame since stream start (heartbeat: send time)
    10   4   dy_um     i32, lateral deviation seam minus torch, + = to the image right
    14   4   dz_um     i32, 0 when unknown
    18   1   quality   u8, 0-100
    19   1   flags     bit0 valid, bit1 hold, bit2 clamped, bit3 watchdog
    20   2   reserved  0
    22   2   crc       CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0)
                       over bytes 0-21, u16 little-endian

**ascii**: ``$WSOFS,seq,t_us,dy_mm,dz_mm,quality,flags_hex*CS\\r\\n`` with the NMEA checksum CS
(XOR of the characters between ``$`` and ``*``, two upper-case hex digits); dy/dz in mm with
3 decimals (1 um), flags as two hex digits. Heartbeat: ``$WSHBT,seq,t_us,flags_hex*CS``.

Acknowledgements (controller -> sensor), same framings: binary type 0x81 with ``seq`` = the
acknowledged sequence number, ``dy_um`` = the torch correction the controller now applies,
``flags`` = status (bit0 CRC error seen since the last ack, bit1 sequence gap seen, bit2
version/type not understood); ASCII ``$WSACK,seq,applied_um,status_hex*CS``.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

SYNC = b"\xaa\x55"
VERSION = 1
TYPE_OFFSET = 1
TYPE_HEARTBEAT = 2
TYPE_ACK = 0x81
FRAME_LEN = 24

FLAG_VALID = 0x01
FLAG_HOLD = 0x02
FLAG_CLAMPED = 0x04
FLAG_WATCHDOG = 0x08

ACK_CRC_ERROR = 0x01
ACK_SEQ_GAP = 0x02
ACK_UNKNOWN = 0x04

_BODY = struct.Struct("<2sBBHIiiBBH")  # 22 bytes: everything before the CRC

# CRC-16/CCITT-FALSE table (poly 0x1021, MSB first)
_CRC_TABLE = []
for _i in range(256):
    _c = _i << 8
    for _ in range(8):
        _c = ((_c << 1) ^ 0x1021) if _c & 0x8000 else (_c << 1)
    _CRC_TABLE.append(_c & 0xFFFF)


def crc16_ccitt_false(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, xorout 0 (check 0x29B1)."""
    t = _CRC_TABLE
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ t[((crc >> 8) ^ b) & 0xFF]
    return crc


def nmea_checksum(body: str) -> int:
    """XOR of the characters of ``body`` (the text between '$' and '*')."""
    cs = 0
    for ch in body.encode("ascii"):
        cs ^= ch
    return cs


@dataclass(frozen=True)
class OffsetFrame:
    """One protocol frame (any type). dy/dz in micrometres."""

    type: int
    seq: int
    t_us: int
    dy_um: int = 0
    dz_um: int = 0
    quality: int = 0
    flags: int = 0

    @property
    def valid(self) -> bool:
        return bool(self.flags & FLAG_VALID)

    @property
    def hold(self) -> bool:
        return bool(self.flags & FLAG_HOLD)


# ----------------------------------------------------------------------------- binary
def _check_fields(f: OffsetFrame) -> None:
    if not (0 <= f.seq <= 0xFFFF):
        raise ValueError(f"seq {f.seq} outside u16")
    if not (0 <= f.t_us <= 0xFFFFFFFF):
        raise ValueError(f"t_us {f.t_us} outside u32")
    for name, v in (("dy_um", f.dy_um), ("dz_um", f.dz_um)):
        if not (-2 ** 31 <= v < 2 ** 31):
            raise ValueError(f"{name} {v} outside i32")
    if not (0 <= f.quality <= 100):
        raise ValueError(f"quality {f.quality} outside 0-100")
    if not (0 <= f.flags <= 0xFF):
        raise ValueError(f"flags {f.flags} outside u8")


def encode_binary(f: OffsetFrame) -> bytes:
    """The 24-byte binary frame."""
    _check_fields(f)
    body = _BODY.pack(SYNC, VERSION, f.type, f.seq, f.t_us, f.dy_um, f.dz_um, f.quality, f.flags, 0)
    return body + struct.pack("<H", crc16_ccitt_false(body))


def decode_binary(buf: bytes) -> OffsetFrame:
    """Decode one 24-byte frame; raises ValueError on a bad sync, CRC or version."""
    if len(buf) != FRAME_LEN:
        raise ValueError(f"frame is {len(buf)} bytes, expected {FRAME_LEN}")
    if buf[:2] != SYNC:
        raise ValueError("bad sync bytes")
    crc = struct.unpack_from("<H", buf, 22)[0]
    if crc16_ccitt_false(buf[:22]) != crc:
        raise ValueError("CRC mismatch")
    _, ver, typ, seq, t_us, dy, dz, q, flags, _ = _BODY.unpack_from(buf, 0)
    if ver != VERSION:
        raise ValueError(f"protocol version {ver}, this side speaks {VERSION}")
    return OffsetFrame(typ, seq, t_us, dy, dz, q, flags)


# ----------------------------------------------------------------------------- ascii
def _sentence(body: str) -> bytes:
    return f"${body}*{nmea_checksum(body):02X}\r\n".encode("ascii")


def encode_ascii(f: OffsetFrame) -> bytes:
    """``$WSOFS,...`` (offset), ``$WSHBT,...`` (heartbeat) or ``$WSACK,...`` (ack)."""
    _check_fields(f)
    if f.type == TYPE_OFFSET:
        return _sentence(f"WSOFS,{f.seq},{f.t_us},{f.dy_um / 1000:.3f},{f.dz_um / 1000:.3f},{f.quality},{f.flags:02X}")
    if f.type == TYPE_HEARTBEAT:
        return _sentence(f"WSHBT,{f.seq},{f.t_us},{f.flags:02X}")
    if f.type == TYPE_ACK:
        return _sentence(f"WSACK,{f.seq},{f.dy_um},{f.flags:02X}")
    raise ValueError(f"frame type {f.type} has no ASCII form")


def _mm_to_um(s: str) -> int:
    return int(round(float(s) * 1000.0))


def decode_ascii(line: bytes | str) -> OffsetFrame:
    """Decode one sentence (with or without the CR LF); raises ValueError when malformed."""
    s = line.decode("ascii") if isinstance(line, (bytes, bytearray)) else line
    s = s.strip()
    if not s.startswith("$") or len(s) < 4 or s[-3] != "*":
        raise ValueError("not a $...*CS sentence")
    body, cs = s[1:-3], s[-2:]
    if int(cs, 16) != nmea_checksum(body):
        raise ValueError("checksum mismatch")
    parts = body.split(",")
    kind = parts[0]
    try:
        if kind == "WSOFS" and len(parts) == 7:
            return OffsetFrame(TYPE_OFFSET, int(parts[1]), int(parts[2]), _mm_to_um(parts[3]), _mm_to_um(parts[4]),
                               int(parts[5]), int(parts[6], 16))
        if kind == "WSHBT" and len(parts) == 4:
            return OffsetFrame(TYPE_HEARTBEAT, int(parts[1]), int(parts[2]), flags=int(parts[3], 16))
        if kind == "WSACK" and len(parts) == 4:
            return OffsetFrame(TYPE_ACK, int(parts[1]), 0, int(parts[2]), flags=int(parts[3], 16))
    except ValueError as exc:
        raise ValueError(f"bad field in {kind}: {exc}") from exc
    raise ValueError(f"unknown sentence {kind!r} or wrong field count")


def encode(f: OffsetFrame, framing: str) -> bytes:
    """Encode in ``framing`` "binary" or "ascii"."""
    if framing == "binary":
        return encode_binary(f)
    if framing == "ascii":
        return encode_ascii(f)
    raise ValueError(f"unknown framing {framing!r} (binary or ascii)")


# ----------------------------------------------------------------------------- stream parsing
class StreamDecoder:
    """Incremental decoder of a byte stream in one framing, resynchronising after garbage.

    ``feed(data)`` returns the frames completed by ``data``; ``crc_errors`` counts frames
    whose sync was found but whose CRC / checksum failed, ``garbage_bytes`` the bytes skipped
    while hunting for a sync.
    """

    def __init__(self, framing: str = "binary", max_line: int = 96) -> None:
        if framing not in ("binary", "ascii"):
            raise ValueError(f"unknown framing {framing!r}")
        self.framing = framing
        self.buf = bytearray()
        self.crc_errors = 0
        self.bad_frames = 0
        self.garbage_bytes = 0
        self.max_line = max_line

    def feed(self, data: bytes) -> list[OffsetFrame]:
        self.buf += data
        return self._binary() if self.framing == "binary" else self._ascii()

    def _binary(self) -> list[OffsetFrame]:
        out = []
        b = self.buf
        while True:
            i = b.find(SYNC)
            if i < 0:
                keep = 1 if b[-1:] == SYNC[:1] else 0
                self.garbage_bytes += len(b) - keep
                del b[:len(b) - keep]
                break
            if i > 0:
                self.garbage_bytes += i
                del b[:i]
            if len(b) < FRAME_LEN:
                break
            chunk = bytes(b[:FRAME_LEN])
            if crc16_ccitt_false(chunk[:22]) != struct.unpack_from("<H", chunk, 22)[0]:
                self.crc_errors += 1
                self.garbage_bytes += 1
                del b[:1]  # resync inside the bad frame
                continue
            try:
                out.append(decode_binary(chunk))
            except ValueError:
                self.bad_frames += 1
            del b[:FRAME_LEN]
        return out

    def _ascii(self) -> list[OffsetFrame]:
        out = []
        b = self.buf
        while True:
            i = b.find(b"$")
            if i < 0:
                self.garbage_bytes += len(b)
                b.clear()
                break
            if i > 0:
                self.garbage_bytes += i
                del b[:i]
            j = b.find(b"\n")
            if j < 0:
                if len(b) > self.max_line:
                    self.bad_frames += 1
                    del b[:1]
                    continue
                break
            line = bytes(b[:j + 1])
            del b[:j + 1]
            if b"$" in line[1:]:  # a sentence was cut: restart at the next '$'
                k = line.rfind(b"$")
                self.bad_frames += 1
                b[:0] = line[k:]
                continue
            try:
                out.append(decode_ascii(line))
            except ValueError as exc:
                if "checksum" in str(exc):
                    self.crc_errors += 1
                else:
                    self.bad_frames += 1
        return out
