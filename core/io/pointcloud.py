"""Point clouds as PLY files (plain numpy; readable by open3d, CloudCompare, MeshLab).

Written as binary little-endian PLY with float64 ``x y z`` (mm) and optional ``intensity``
(float32) and ``red green blue`` (uint8) vertex properties. The header carries
``comment weldscope schema_version 1`` and ``comment units mm``. ``read_ply`` reads that and any
ASCII / binary-little-endian PLY with float/double x, y, z. Writes are atomic.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from core.errors import InputError
from core.io.atomic import write_bytes_atomic

SCHEMA_VERSION = 1

_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def write_ply(path: str | Path, points: np.ndarray, intensity: np.ndarray | None = None,
              colors: np.ndarray | None = None, comment: str = "") -> Path:
    """Write (N, 3) points (mm) to a binary PLY; returns the path."""
    p = np.asarray(points, float).reshape(-1, 3)
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    if intensity is not None:
        fields.append(("intensity", "<f4"))
    if colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    rec = np.empty(len(p), dtype=fields)
    rec["x"], rec["y"], rec["z"] = p[:, 0], p[:, 1], p[:, 2]
    if intensity is not None:
        rec["intensity"] = np.asarray(intensity, float).reshape(-1)
    if colors is not None:
        c = np.asarray(colors).reshape(-1, 3)
        rec["red"], rec["green"], rec["blue"] = c[:, 0], c[:, 1], c[:, 2]
    names = {"<f8": "double", "<f4": "float", "u1": "uchar"}
    header = ["ply", "format binary_little_endian 1.0", f"comment weldscope schema_version {SCHEMA_VERSION}",
              "comment units mm"]
    if comment:
        header += [f"comment {line}" for line in comment.splitlines()]
    header.append(f"element vertex {len(p)}")
    header += [f"property {names[t]} {n}" for n, t in fields]
    header.append("end_header")
    data = ("\n".join(header) + "\n").encode("ascii") + rec.tobytes()
    return write_bytes_atomic(path, data)


def read_ply(path: str | Path) -> dict[str, np.ndarray]:
    """Vertex properties of a PLY file: {"points": (N, 3), and any other property by name}."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"Point cloud {path} does not exist.") from None
    end = raw.find(b"end_header")
    if not raw.startswith(b"ply") or end < 0:
        raise InputError(f"{path} is not a PLY file.")
    nl = raw.find(b"\n", end)
    header = raw[:nl].decode("ascii", "replace").splitlines()
    body = raw[nl + 1:]
    fmt, n, props, in_vertex = None, 0, [], False
    for line in header:
        t = line.split()
        if not t:
            continue
        if t[0] == "format":
            fmt = t[1]
        elif t[0] == "element":
            in_vertex = t[1] == "vertex"
            if in_vertex:
                n = int(t[2])
        elif t[0] == "property" and in_vertex:
            if t[1] == "list":
                raise InputError(f"{path}: list properties in the vertex element are not supported.")
            props.append((t[2], _PLY_TYPES.get(t[1], "f4")))
    if fmt == "ascii":
        arr = np.loadtxt(body.decode("ascii").splitlines()[:n], ndmin=2) if n else np.zeros((0, len(props)))
        out = {name: arr[:, k] for k, (name, _) in enumerate(props)}
    elif fmt == "binary_little_endian":
        dt = np.dtype([(name, "<" + t) for name, t in props])
        rec = np.frombuffer(body[: n * dt.itemsize], dtype=dt, count=n)
        out = {name: rec[name].astype(float) for name, _ in props}
    else:
        raise InputError(f"{path}: PLY format '{fmt}' is not supported (ascii or binary_little_endian).")
    for k in ("x", "y", "z"):
        if k not in out:
            raise InputError(f"{path}: the vertices have no '{k}' property.")
    out["points"] = np.column_stack([out.pop("x"), out.pop("y"), out.pop("z")])
    return out
