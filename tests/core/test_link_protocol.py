"""Protocol v1: byte layout, CRC-16/CCITT-FALSE, ASCII sentences, stream resynchronisation.

Ground truth here is independent of core.link.protocol: a bit-by-bit CRC written from the
algorithm's definition, struct unpacking of the documented offsets, and a hand-built NMEA
checksum.
"""
from __future__ import annotations

import struct
from functools import reduce

import pytest

from core.link import protocol as P


def crc_bitwise(data: bytes) -> int:
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def test_crc_check_value_and_reference():
    assert P.crc16_ccitt_false(b"123456789") == 0x29B1  # the catalogued check value
    for data in (b"", b"\x00", b"\xff" * 22, bytes(range(22))):
        assert P.crc16_ccitt_false(data) == crc_bitwise(data)


def test_binary_layout_matches_the_documented_offsets():
    f = P.OffsetFrame(P.TYPE_OFFSET, seq=0xBEEF, t_us=123456789, dy_um=-1234, dz_um=56, quality=87,
                      flags=P.FLAG_VALID | P.FLAG_CLAMPED)
    b = P.encode_binary(f)
    assert len(b) == 24
    assert b[0:2] == b"\xaa\x55" and b[2] == 1 and b[3] == 1
    assert struct.unpack_from("<H", b, 4)[0] == 0xBEEF
    assert struct.unpack_from("<I", b, 6)[0] == 123456789
    assert struct.unpack_from("<i", b, 10)[0] == -1234
    assert struct.unpack_from("<i", b, 14)[0] == 56
    assert b[18] == 87 and b[19] == 0x05
    assert b[20:22] == b"\x00\x00"
    assert struct.unpack_from("<H", b, 22)[0] == crc_bitwise(b[:22])
    assert P.decode_binary(b) == f


def test_binary_rejects_corruption():
    b = bytearray(P.encode_binary(P.OffsetFrame(P.TYPE_OFFSET, 1, 2, 3, 4, 5, 1)))
    for i in range(2, 22):
        bad = bytearray(b)
        bad[i] ^= 0x10
        with pytest.raises(ValueError):
            P.decode_binary(bytes(bad))
    wrong_version = bytearray(b)
    wrong_version[2] = 2
    wrong_version[22:24] = struct.pack("<H", crc_bitwise(bytes(wrong_version[:22])))
    with pytest.raises(ValueError, match="version"):
        P.decode_binary(bytes(wrong_version))


def test_field_ranges_are_enforced():
    with pytest.raises(ValueError):
        P.encode_binary(P.OffsetFrame(P.TYPE_OFFSET, 70000, 0))
    with pytest.raises(ValueError):
        P.encode_binary(P.OffsetFrame(P.TYPE_OFFSET, 1, 0, quality=101))


def test_ascii_sentence_exact_text_and_checksum():
    f = P.OffsetFrame(P.TYPE_OFFSET, seq=7, t_us=123456, dy_um=-125, dz_um=0, quality=87, flags=0x01)
    s = P.encode_ascii(f)
    body = "WSOFS,7,123456,-0.125,0.000,87,01"
    cs = reduce(lambda a, c: a ^ ord(c), body, 0)
    assert s == f"${body}*{cs:02X}\r\n".encode()
    assert P.decode_ascii(s) == f
    hb = P.OffsetFrame(P.TYPE_HEARTBEAT, seq=8, t_us=5, flags=0)
    assert P.encode_ascii(hb).startswith(b"$WSHBT,8,5,00*")
    assert P.decode_ascii(P.encode_ascii(hb)) == hb
    with pytest.raises(ValueError, match="checksum"):
        P.decode_ascii(s.replace(b"87", b"88"))


@pytest.mark.parametrize("framing", ["binary", "ascii"])
def test_stream_decoder_resyncs_after_garbage_and_corruption(framing):
    frames = [P.OffsetFrame(P.TYPE_OFFSET, i, i * 10, i - 50, 0, 90, 1) for i in range(100)]
    blobs = [P.encode(f, framing) for f in frames]
    bad = bytearray(blobs[40])
    bad[len(bad) // 2] ^= 0x01  # one corrupted frame in the middle
    blobs[40] = bytes(bad)
    stream = b"\x00\x13garbage\xaa" + b"".join(blobs[:70]) + b"\xaa\x55\x01" + b"".join(blobs[70:])
    dec = P.StreamDecoder(framing)
    out = []
    for k in range(0, len(stream), 7):  # arbitrary chunking, like serial reads
        out += dec.feed(stream[k:k + 7])
    got = [f.seq for f in out]
    assert got == [i for i in range(100) if i != 40]
    assert dec.crc_errors + dec.bad_frames >= 1
    assert all(f == frames[f.seq] for f in out)


def test_the_documented_examples():
    f = P.OffsetFrame(P.TYPE_OFFSET, 7, 123456, -125, 0, 87, P.FLAG_VALID)
    assert P.encode_binary(f).hex(" ").upper() == "AA 55 01 01 07 00 40 E2 01 00 83 FF FF FF 00 00 00 00 57 01 00 00 A5 4B"
    assert P.encode_ascii(f) == b"$WSOFS,7,123456,-0.125,0.000,87,01*4B\r\n"
