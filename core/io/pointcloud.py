"""Point clouds as PLY files (plain numpy; readable by open3d, CloudCompare, MeshLab).

The one PLY point-cloud reader and writer of Weldscope (scan sessions' ``points.ply`` in
``core.io.scan_session`` and ``weldscope profile --ply`` both use it).

Written as binary little-endian PLY with float64 ``x y z`` (mm), then the optional vertex
properties in this order: ``intensity`` (float32), ``red green blue`` (uint8) and any ``extra``
scalar properties (e.g. the scan session's ``uchar repaired``). The header carries
``comment weldscope schema_version 1`` and ``comment units mm``, then the caller's comments.
``read_ply`` reads that and any ASCII / binary-little-endian PLY whose vertex element has
scalar properties with x, y, z (other elements, e.g. mesh faces, are skipped). Writes are atomic.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from core.errors import InputError
from core.io.atomic import write_bytes_atomic

SCHEMA_VERSION = 1

_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
#: numpy type code -> the PLY type name written for it
_PLY_NAMES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int", "u4": "uint",
              "f4": "float", "f8": "double"}


def _extra_field(name: str, values: np.ndarray, n: int) -> tuple[str, str, np.ndarray]:
    """(name, numpy type code, (n,) values) of one extra vertex property; bool is stored as uchar 0/1."""
    v = np.asarray(values).reshape(-1)
    if v.dtype == bool:
        v = v.astype(np.uint8)
    code = v.dtype.str[1:]
    if code not in _PLY_NAMES:
        raise InputError(f"PLY property '{name}' has values of type {v.dtype}; give them as one of "
                         f"{', '.join(np.dtype(c).name for c in _PLY_NAMES)} (or bool).")
    if v.size != n:
        raise InputError(f"PLY property '{name}' has {v.size} values for {n} points.")
    return name, code, v


def encode_ply(points: np.ndarray, intensity: np.ndarray | None = None, colors: np.ndarray | None = None,
               extra: Mapping[str, np.ndarray] | None = None, comments: Iterable[str] = ()) -> bytes:
    """The bytes of a binary little-endian PLY of (N, 3) ``points`` (mm).

    Vertex properties: double x y z; float intensity (when given); uchar red green blue (when
    ``colors`` (N, 3) is given); then each ``extra`` property in its order, typed by its array
    (bool -> uchar 0/1, uint8 -> uchar, float32 -> float, float64 -> double, ...). Each of
    ``comments`` becomes one ``comment`` line after the schema_version and units comments.
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    cols: list[tuple[str, str, np.ndarray]] = [("x", "f8", p[:, 0]), ("y", "f8", p[:, 1]), ("z", "f8", p[:, 2])]
    if intensity is not None:
        cols.append(("intensity", "f4", np.asarray(intensity, np.float64).reshape(-1)))
    if colors is not None:
        c = np.asarray(colors).reshape(-1, 3)
        cols += [("red", "u1", c[:, 0]), ("green", "u1", c[:, 1]), ("blue", "u1", c[:, 2])]
    cols += [_extra_field(name, v, len(p)) for name, v in (extra or {}).items()]
    rec = np.empty(len(p), dtype=[(name, "<" + code) for name, code, _ in cols])
    for name, _, v in cols:
        rec[name] = v
    header = ["ply", "format binary_little_endian 1.0", f"comment weldscope schema_version {SCHEMA_VERSION}",
              "comment units mm"]
    header += [f"comment {line}" for line in comments]
    header.append(f"element vertex {len(p)}")
    header += [f"property {_PLY_NAMES[code]} {name}" for name, code, _ in cols]
    header.append("end_header")
    return ("\n".join(header) + "\n").encode("ascii") + rec.tobytes()


def write_ply(path: str | Path, points: np.ndarray, intensity: np.ndarray | None = None,
              colors: np.ndarray | None = None, comment: str = "",
              extra: Mapping[str, np.ndarray] | None = None) -> Path:
    """Write (N, 3) points (mm) to a binary PLY atomically (see ``encode_ply``); returns the path.

    ``comment``: free text, one header comment line per text line.
    """
    return write_bytes_atomic(path, encode_ply(points, intensity, colors, extra, comment.splitlines()))


def _parse_header(path: Path, raw: bytes) -> tuple[str | None, list[tuple[str, int, list[tuple[str, str]]]], int]:
    """(format, [(element, count, [(property, type as written)])], offset of the body) of a PLY."""
    end = raw.find(b"end_header")
    if not raw.startswith(b"ply") or end < 0:
        raise InputError(f"{path} is not a PLY file (no PLY header).")
    nl = raw.find(b"\n", end)
    if nl < 0:
        nl = len(raw)
    fmt, elements = None, []
    for line in raw[:nl].decode("ascii", "replace").splitlines():
        t = line.split()
        if not t:
            continue
        if t[0] == "format" and len(t) > 1:
            fmt = t[1]
        elif t[0] == "element":
            try:
                elements.append((t[1], int(t[2]), []))
            except (IndexError, ValueError):
                what = t[1] if len(t) > 1 else "element"
                raise InputError(f"{path}: the PLY header's {what} count is not a number.") from None
        elif t[0] == "property" and elements:   # (name, type): "float" or "list uchar int"
            elements[-1][2].append((t[-1], " ".join(t[1:-1])) if len(t) > 2 else ("", " ".join(t[1:])))
    return fmt, elements, nl + 1


def _vertex_dtype(path: Path, props: list[tuple[str, str]]) -> np.dtype:
    """The little-endian record dtype of scalar PLY properties; InputError for lists / unknown types."""
    out = []
    for name, typ in props:
        if typ.startswith("list"):
            raise InputError(f"{path}: list properties in the vertex element are not supported.")
        if typ not in _PLY_TYPES or not name:
            raise InputError(f"{path}: unsupported vertex property '{typ} {name}'.")
        out.append((name, "<" + _PLY_TYPES[typ]))
    return np.dtype(out)


def read_ply(path: str | Path) -> dict[str, np.ndarray]:
    """Vertex properties of a PLY file: {"points": (N, 3) float64, and every other property by name (N,) float64}.

    Reads ASCII and binary little-endian PLY; elements other than ``vertex`` are skipped.
    Raises InputError naming the file and the problem (missing, not a PLY, truncated,
    unsupported encoding or property, no x / y / z).
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"Point cloud {path} does not exist.") from None
    fmt, elements, start = _parse_header(path, raw)
    if fmt not in ("ascii", "binary_little_endian"):
        raise InputError(f"{path}: PLY format '{fmt}' is not supported (ascii or binary_little_endian).")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise InputError(f"{path}: the PLY file has no vertex element.")
    k = names.index("vertex")
    n, props = elements[k][1], elements[k][2]
    dt = _vertex_dtype(path, props)
    before = elements[:k]
    if fmt == "ascii":
        skip = sum(count for _, count, _ in before)   # one line per entry
        try:
            lines = raw[start:].decode("ascii").splitlines()[skip: skip + n]
        except UnicodeDecodeError:
            raise InputError(f"{path}: the ASCII PLY holds bytes that are not text.") from None
        have = len(lines)
    else:
        skip = sum(count * _vertex_dtype(path, p).itemsize for _, count, p in before)
        body = raw[start + skip:]
        have = len(body) // dt.itemsize if dt.itemsize else 0
    if have < n:
        raise InputError(f"{path} is truncated: it holds {have} of its {n} points (the file was cut off while "
                         f"being copied or written).")
    for axis in ("x", "y", "z"):
        if axis not in dt.names:
            raise InputError(f"{path}: the vertices have no '{axis}' property.")
    if fmt == "ascii":
        try:
            arr = np.loadtxt(lines, ndmin=2) if n else np.zeros((0, len(props)))
        except ValueError as exc:
            raise InputError(f"{path}: a vertex line of the ASCII PLY is damaged ({exc}).") from None
        if arr.shape[1] < len(props):
            raise InputError(f"{path}: the vertex lines have {arr.shape[1]} values, the header names {len(props)}.")
        cols = {name: arr[:, j] for j, name in enumerate(dt.names)}
    else:
        rec = np.frombuffer(body[: n * dt.itemsize], dtype=dt, count=n)
        cols = {name: rec[name] for name in dt.names}
    out = {name: np.asarray(v, np.float64) for name, v in cols.items() if name not in ("x", "y", "z")}
    out["points"] = np.column_stack([cols["x"], cols["y"], cols["z"]]).astype(np.float64)
    return out
