"""Height-map files: .npy (+ side JSON), CSV and X3P (ISO 25178-72), read and write.

All heights are mm in memory (``core.surface.heightmap.HeightMap``); rows run along y.

- ``.npy``: a 2-D float array of heights in mm (NaN = not measured). The spacing is in the side
  file ``<name>.json`` next to it: ``{"schema_version": 1, "kind": "weldscope.heightmap",
  "dx_mm": .., "dy_mm": .., "x0_mm": .., "y0_mm": .., "units": "mm"}``, or given by the caller
  (``spacing_mm``, the CLI's ``--spacing-mm``).
- ``.csv``: one line per row (y), comma-separated heights in mm, empty or ``nan`` = not measured.
  Lines starting with ``#`` are comments; ``# dx_mm=0.05, dy_mm=0.05`` (optionally ``x0_mm``,
  ``y0_mm``) gives the spacing. Written with that header.
- ``.x3p``: ISO 25178-72 (the openGPS ISO 5436-2 XML format that MountainsMap and Gwyddion open):
  a zip with ``main.xml`` (Record1: revision, feature type SUR, axes CX/CY incremental with
  their increments in metres, CZ absolute; Record2: date, instrument, probing system, comment;
  Record3: matrix dimension and the link to ``bindata/data.bin`` with its MD5; Record4: the
  checksum file) and ``md5checksum.hex`` (MD5 of main.xml). Point data little-endian, x
  fastest, metres; NaN marks points not measured (float types), ``bindata/valid.bin`` is read
  for integer types. The reader accepts both revisions ("ISO5436 - 2000" and
  "ISO25178-72:2017/DAM1"), data types I/L/F/D, binary or DataList data.

A spacing given by the caller that disagrees with the one in the file is refused (a wrong
spacing silently changes every lateral figure).
"""
from __future__ import annotations

import hashlib
import io
import json
import math
import re
import zipfile
import xml.etree.ElementTree as ET
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from core.errors import InputError
from core.io.atomic import write_bytes_atomic, write_json_atomic, write_text_atomic
from core.surface.heightmap import HeightMap

SIDE_KIND = "weldscope.heightmap"
X3P_NS = "http://www.opengps.eu/2008/ISO5436_2"
X3P_TYPES = {"I": "<i2", "L": "<i4", "F": "<f4", "D": "<f8"}
SUFFIXES = (".npy", ".csv", ".x3p")


def side_json_path(npy_path: str | Path) -> Path:
    return Path(npy_path).with_suffix(".json")


def _check_spacing_value(v: float, what: str, source: str) -> float:
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise InputError(f"{source}: the {what} spacing {v!r} is not a number; give it in mm (e.g. 0.02).") from None
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"{source}: the {what} spacing is {v!r} mm; it must be a positive number of mm (e.g. 0.02 for 20 um).")
    return v


def _merge_spacing(file_sp: tuple[float, float] | None, arg: float | None, source: str) -> tuple[float, float]:
    if arg is not None:
        a = _check_spacing_value(arg, "given", source)
        if file_sp is not None:
            for f in file_sp:
                if abs(f - a) > 0.01 * f:
                    raise InputError(
                        f"{source}: the file says the spacing is {file_sp[0]:g} x {file_sp[1]:g} mm but {a:g} mm was given. "
                        f"Leave out --spacing-mm to use the file's, or fix the file.")
        return (a, a) if file_sp is None else file_sp
    if file_sp is None:
        raise InputError(f"{source} does not say its spacing. Give it with --spacing-mm (mm between points, e.g. 0.02) "
                         f"or put it in a side file {Path(source).with_suffix('.json').name}.")
    return file_sp


def read_heightmap(path: str | Path, spacing_mm: float | None = None) -> HeightMap:
    """Read a height map (.npy, .csv, .x3p); ``spacing_mm`` for files that do not carry it."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"height map {p} does not exist.")
    suf = p.suffix.lower()
    if suf == ".npy":
        return _read_npy(p, spacing_mm)
    if suf == ".csv":
        return _read_csv(p, spacing_mm)
    if suf == ".x3p":
        return _read_x3p(p, spacing_mm)
    raise InputError(f"{p}: unknown height-map type '{p.suffix}'; use .npy (+ .json), .csv or .x3p.")


def write_heightmap(path: str | Path, hm: HeightMap, comment: str = "") -> Path:
    """Write ``hm`` by the file's suffix (.npy writes the side .json too). Atomic."""
    p = Path(path)
    suf = p.suffix.lower()
    if suf == ".npy":
        buf = io.BytesIO()
        np.save(buf, np.ascontiguousarray(hm.z_mm, np.float64), allow_pickle=False)
        write_bytes_atomic(p, buf.getvalue())
        write_json_atomic(side_json_path(p), {"schema_version": 1, "kind": SIDE_KIND, "dx_mm": hm.dx_mm, "dy_mm": hm.dy_mm,
                                              "x0_mm": hm.x0_mm, "y0_mm": hm.y0_mm, "units": "mm", "rows": "y",
                                              "comment": comment})
        return p
    if suf == ".csv":
        out = io.StringIO()
        out.write(f"# weldscope height map, heights in mm, rows along y{', ' + comment if comment else ''}\n")
        out.write(f"# dx_mm={hm.dx_mm!r}, dy_mm={hm.dy_mm!r}, x0_mm={hm.x0_mm!r}, y0_mm={hm.y0_mm!r}\n")
        for row in hm.z_mm:
            out.write(",".join("" if not np.isfinite(v) else repr(float(v)) for v in row) + "\n")
        return write_text_atomic(p, out.getvalue())
    if suf == ".x3p":
        return write_bytes_atomic(p, x3p_bytes(hm, comment))
    raise InputError(f"{p}: unknown height-map type '{p.suffix}'; use .npy, .csv or .x3p.")


# ----------------------------------------------------------------------------- npy / csv
def _as_map(z: np.ndarray, source: str) -> np.ndarray:
    if z.ndim != 2:
        raise InputError(f"{source} holds an array of shape {z.shape}; a height map is 2-D (rows along y).")
    if z.shape[0] < 2 or z.shape[1] < 2:
        raise InputError(f"{source} is only {z.shape[0]} x {z.shape[1]} points; a height map needs at least 2 x 2.")
    if not np.issubdtype(z.dtype, np.number):
        raise InputError(f"{source} does not hold numbers (dtype {z.dtype}).")
    return z.astype(np.float64)


def _read_npy(p: Path, spacing_mm: float | None) -> HeightMap:
    try:
        z = np.load(p, allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise InputError(f"{p} is not a readable .npy array ({exc}).") from None
    z = _as_map(np.asarray(z), str(p))
    side = side_json_path(p)
    file_sp = None
    x0 = y0 = 0.0
    if side.exists():
        try:
            d = json.loads(side.read_text(encoding="utf-8"))
            file_sp = (_check_spacing_value(d["dx_mm"], "x", str(side)), _check_spacing_value(d["dy_mm"], "y", str(side)))
            x0, y0 = float(d.get("x0_mm", 0.0)), float(d.get("y0_mm", 0.0))
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise InputError(f"side file {side} is not a height-map description with dx_mm and dy_mm ({exc!r}).") from None
    dx, dy = _merge_spacing(file_sp, spacing_mm, str(p))
    return HeightMap(z, dx, dy, x0, y0, meta={"source": str(p)})


_KV = re.compile(r"([a-z0-9_]+)\s*[=:]\s*([-+0-9.eE]+)")


def _read_csv(p: Path, spacing_mm: float | None) -> HeightMap:
    rows: list[list[float]] = []
    meta: dict[str, float] = {}
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{p} is not a text CSV file.") from None
    for ln, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            for k, v in _KV.findall(s.lower()):
                try:
                    meta[k] = float(v)
                except ValueError:
                    pass
            continue
        cells = [c.strip() for c in re.split(r"[,;\t]", s)]
        try:
            rows.append([float(c) if c and c.lower() != "nan" else math.nan for c in cells])
        except ValueError:
            raise InputError(f"{p}, line {ln}: '{s[:40]}' is not a row of numbers. A height-map CSV has one row of "
                             f"heights (mm) per line; comments start with '#'.") from None
    if not rows:
        raise InputError(f"{p} holds no heights.")
    n = {len(r) for r in rows}
    if len(n) != 1:
        raise InputError(f"{p}: the rows have different lengths ({sorted(n)[:4]} values); a height map is a full grid.")
    z = _as_map(np.array(rows), str(p))
    file_sp = None
    if "dx_mm" in meta or "dy_mm" in meta:
        dx = meta.get("dx_mm", meta.get("dy_mm"))
        dy = meta.get("dy_mm", dx)
        file_sp = (_check_spacing_value(dx, "x", str(p)), _check_spacing_value(dy, "y", str(p)))
    dx, dy = _merge_spacing(file_sp, spacing_mm, str(p))
    return HeightMap(z, dx, dy, meta.get("x0_mm", 0.0), meta.get("y0_mm", 0.0), meta={"source": str(p)})


# ----------------------------------------------------------------------------- x3p
def _sub(parent: ET.Element, tag: str, text: object | None = None) -> ET.Element:
    e = ET.SubElement(parent, tag)
    if text is not None:
        e.text = str(text)
    return e


def x3p_bytes(hm: HeightMap, comment: str = "") -> bytes:
    """The X3P (ISO 25178-72:2017) container of ``hm``, heights as 64-bit floats in metres."""
    data = np.ascontiguousarray(hm.z_mm * 1e-3, "<f8")
    payload = data.tobytes()
    ny, nx = data.shape
    root = ET.Element("p:ISO5436_2", {"xmlns:p": X3P_NS, "xmlns:xsi": "http://www.w3.org/2001/XMLSchema-instance",
                                      "xsi:schemaLocation": f"{X3P_NS} {X3P_NS}/ISO5436_2.xsd"})
    r1 = _sub(root, "Record1")
    _sub(r1, "Revision", "ISO5436 - 2000")
    _sub(r1, "FeatureType", "SUR")
    axes = _sub(r1, "Axes")
    for name, step, off in (("CX", hm.dx_mm, hm.x0_mm), ("CY", hm.dy_mm, hm.y0_mm)):
        ax = _sub(axes, name)
        _sub(ax, "AxisType", "I")
        _sub(ax, "DataType", "D")
        _sub(ax, "Increment", repr(step * 1e-3))
        _sub(ax, "Offset", repr(off * 1e-3))
    cz = _sub(axes, "CZ")
    _sub(cz, "AxisType", "A")
    _sub(cz, "DataType", "D")
    _sub(cz, "Increment", "1")
    _sub(cz, "Offset", "0")
    now = datetime.now(timezone.utc).astimezone().isoformat(timespec="seconds")
    r2 = _sub(root, "Record2")
    _sub(r2, "Date", now)
    _sub(r2, "Creator", "Weldscope")
    ins = _sub(r2, "Instrument")
    _sub(ins, "Manufacturer", "Weldscope")
    _sub(ins, "Model", "laser line scanner")
    _sub(ins, "Serial", "not available")
    _sub(ins, "Version", "1")
    _sub(r2, "CalibrationDate", now)
    ps = _sub(r2, "ProbingSystem")
    _sub(ps, "Type", "NonContacting")
    _sub(ps, "Identification", "laser triangulation")
    _sub(r2, "Comment", comment or "written by Weldscope; heights in metres")
    r3 = _sub(root, "Record3")
    md = _sub(r3, "MatrixDimension")
    _sub(md, "SizeX", nx)
    _sub(md, "SizeY", ny)
    _sub(md, "SizeZ", 1)
    dl = _sub(r3, "DataLink")
    _sub(dl, "PointDataLink", "bindata/data.bin")
    _sub(dl, "MD5ChecksumPointData", hashlib.md5(payload).hexdigest().upper())
    r4 = _sub(root, "Record4")
    _sub(r4, "ChecksumFile", "md5checksum.hex")
    ET.indent(root, space="  ")
    main = ('<?xml version="1.0" encoding="UTF-8" standalone="no"?>\n' + ET.tostring(root, encoding="unicode") + "\n").encode("utf-8")
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("main.xml", main)
        zf.writestr("bindata/data.bin", payload)
        zf.writestr("md5checksum.hex", f"{hashlib.md5(main).hexdigest()} *main.xml\n")
    return buf.getvalue()


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _find(e: ET.Element | None, path: str) -> ET.Element | None:
    """Find by local names (the schema leaves children unqualified, but some writers qualify them)."""
    if e is None:
        return None
    cur = e
    for part in path.split("/"):
        nxt = None
        for ch in cur:
            if _local(ch.tag) == part:
                nxt = ch
                break
        if nxt is None:
            return None
        cur = nxt
    return cur


def _text(e: ET.Element | None, path: str, source: str, required: bool = True) -> str | None:
    f = _find(e, path)
    if f is None or f.text is None or not f.text.strip():
        if required:
            raise InputError(f"{source} is not a complete X3P file: {path} is missing in main.xml.")
        return None
    return f.text.strip()


def _mm(metres_text: str) -> float:
    """metres (text) -> mm, rounded to 12 significant digits so 3e-05 m reads back as 0.03 mm."""
    return float(f"{float(metres_text) * 1e3:.12g}")


def _read_x3p(p: Path, spacing_mm: float | None) -> HeightMap:
    src = str(p)
    if not zipfile.is_zipfile(p):
        raise InputError(f"{src} is not an X3P file: an X3P file is a zip archive (ISO 25178-72), this one is not.")
    try:
        with zipfile.ZipFile(p) as zf:
            names = set(zf.namelist())
            if "main.xml" not in names:
                raise InputError(f"{src} is a zip archive but not an X3P file: it has no main.xml.")
            main = zf.read("main.xml")
            if "md5checksum.hex" in names:
                want = zf.read("md5checksum.hex").decode("ascii", "replace").split()
                if want and re.fullmatch(r"[0-9a-fA-F]{32}", want[0]) and want[0].lower() != hashlib.md5(main).hexdigest():
                    raise InputError(f"{src}: main.xml does not match its MD5 checksum; the file is damaged.")
            try:
                root = ET.fromstring(main)
            except ET.ParseError as exc:
                raise InputError(f"{src}: main.xml is not valid XML ({exc}).") from None
            if _local(root.tag) != "ISO5436_2":
                raise InputError(f"{src}: main.xml is not an ISO 5436-2 / 25178-72 document (root <{_local(root.tag)}>).")
            r1, r3 = _find(root, "Record1"), _find(root, "Record3")
            if r1 is None or r3 is None:
                raise InputError(f"{src} is not a complete X3P file: Record1 or Record3 is missing.")
            ft = _text(r1, "FeatureType", src)
            if ft != "SUR":
                kind = {"PRF": "a profile", "PCL": "a point cloud"}.get(ft, f"feature type {ft}")
                raise InputError(f"{src} holds {kind}, not a surface (SUR); Weldscope reads areal height maps only.")
            axes = _find(r1, "Axes")
            for ax in ("CX", "CY"):
                if _text(axes, f"{ax}/AxisType", src) != "I":
                    raise InputError(f"{src}: the {ax} axis is absolute (irregular points); only regular grids are supported.")
            try:
                dx = _mm(_text(axes, "CX/Increment", src))
                dy = _mm(_text(axes, "CY/Increment", src))
                x0 = _mm(_text(axes, "CX/Offset", src, False) or "0")
                y0 = _mm(_text(axes, "CY/Offset", src, False) or "0")
            except ValueError:
                raise InputError(f"{src}: an axis increment or offset in main.xml is not a number.") from None
            dt = _text(axes, "CZ/DataType", src)
            if dt not in X3P_TYPES:
                raise InputError(f"{src}: unknown CZ data type '{dt}' (expected I, L, F or D).")
            zinc = float(_text(axes, "CZ/Increment", src, False) or 1.0)
            zoff = float(_text(axes, "CZ/Offset", src, False) or 0.0)
            nx = int(_text(r3, "MatrixDimension/SizeX", src))
            ny = int(_text(r3, "MatrixDimension/SizeY", src))
            nz = int(_text(r3, "MatrixDimension/SizeZ", src))
            if nz != 1:
                raise InputError(f"{src} has {nz} layers; only single-layer surfaces are supported.")
            link = _text(r3, "DataLink/PointDataLink", src, False)
            valid = None
            if link is not None:
                if link not in names:
                    raise InputError(f"{src}: the point data {link} named in main.xml is not in the archive.")
                raw = zf.read(link)
                md5 = _text(r3, "DataLink/MD5ChecksumPointData", src, False)
                if md5 and re.fullmatch(r"[0-9a-fA-F]{32}", md5) and md5.lower() != hashlib.md5(raw).hexdigest():
                    raise InputError(f"{src}: the point data do not match their MD5 checksum; the file is damaged.")
                need = nx * ny * np.dtype(X3P_TYPES[dt]).itemsize
                if len(raw) < need:
                    raise InputError(f"{src}: {link} holds {len(raw)} bytes, {nx} x {ny} points of type {dt} need {need}.")
                vals = np.frombuffer(raw[:need], X3P_TYPES[dt]).astype(np.float64)
                vlink = _text(r3, "DataLink/ValidPointsLink", src, False)
                if vlink and vlink in names:
                    bits = np.frombuffer(zf.read(vlink), np.uint8)
                    valid = np.unpackbits(bits, count=nx * ny, bitorder="little").astype(bool)
            else:
                dl = _find(r3, "DataList")
                if dl is None:
                    raise InputError(f"{src}: Record3 has neither DataLink nor DataList; there are no heights.")
                items = [d.text for d in dl if _local(d.tag) == "Datum"]
                if len(items) != nx * ny:
                    raise InputError(f"{src}: DataList holds {len(items)} values, {nx} x {ny} expected.")
                vals = np.array([float(t) if t and t.strip() else math.nan for t in items])
    except zipfile.BadZipFile as exc:
        raise InputError(f"{src} is a damaged zip archive ({exc}); it cannot be an X3P file.") from None
    z = (vals * zinc + zoff) * 1e3
    if valid is not None:
        z[~valid] = np.nan
    z[~np.isfinite(z)] = np.nan
    z = z.reshape(ny, nx)
    for v, what in ((dx, "x"), (dy, "y")):
        _check_spacing_value(v, what, src)
    dx, dy = _merge_spacing((dx, dy), spacing_mm, src)
    return HeightMap(z, dx, dy, x0, y0, meta={"source": src})
