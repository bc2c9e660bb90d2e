"""Scan sessions (format v1): one folder per stored scan, with its point cloud, height map and report.

A scan session is what a technician keeps of one scan of a weld or a specimen::

    <folder>/manifest.json       format "weldscope-scan", schema_version 1, created, source, calibrations,
                                 units, frame, counts, spacing, the files present, one-line summary
    <folder>/points.ply          point cloud (mm): double x y z, float intensity (if known),
                                 uchar repaired (1 = filled in by the lost-data repair), binary little-endian
    <folder>/heightmap.npy       height map (mm, rows along y, NaN = not measured) ...
    <folder>/heightmap.json      ... and its spacing / origin (core.io.heightmap_files side file)
    <folder>/repaired_mask.npy   optional: bool (rows, cols), cells of the height map that were repaired
    <folder>/report.json         optional: ISO 25178 parameters, DTC, Tamura, segment figures, grade
    <folder>/s_best.npy          optional: per-cell local coarseness S_best (px) of the segment analysis

Every file is written atomically (``core.io.atomic``), the manifest last, so a folder with a
manifest is complete up to the moment a later file was replaced. ``open_scan_session`` reads what
is there and lists, in technician words, what is missing or damaged and what can still be shown.
Documented in docs/scan-format.md.

``analyse_heightmap`` builds the report only from public ``core.surface`` functions (no new
maths): ``analysis.analyse_map`` for the whole map, ``segments.segment_figures`` per 5 mm
segment, ``grading`` for the grades. Units: mm inside; the report's heights are in um as in
``weldscope roughness --json``.
"""
from __future__ import annotations

import io
import json
import math
import os
import re
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from core.errors import CompatibilityError, InputError, WeldscopeError
from core.io.atomic import write_bytes_atomic, write_json_atomic
from core.io.heightmap_files import read_heightmap, write_heightmap
from core.io.pointcloud import encode_ply, read_ply
from core.progress import Cancelled, Progress, report as report_progress
from core.surface.heightmap import HeightMap

FORMAT = "weldscope-scan"
SCHEMA_VERSION = 1
REPORT_KIND = "weldscope.scan-report"
CATALOG_KIND = "scan"
FRAMES = ("sensor", "base", "workpiece", "unknown")
FRAME_TEXT = {
    "sensor": "sensor frame of the scan (x along the laser line, y along the travel, z up towards the camera)",
    "base": "robot base frame (mm)",
    "workpiece": "workpiece frame (x across the weld, y along the weld, z up)",
    "unknown": "the frame of the imported file (x along its columns, y along its rows, z its heights)",
}

MANIFEST = "manifest.json"
POINTS = "points.ply"
HEIGHTMAP = "heightmap.npy"
HEIGHTMAP_META = "heightmap.json"
REPAIRED_MASK = "repaired_mask.npy"
REPORT = "report.json"
S_BEST = "s_best.npy"
PART_FILES = (POINTS, HEIGHTMAP, HEIGHTMAP_META, REPAIRED_MASK, REPORT, S_BEST)

#: the figures of the whole map, same keys as ``weldscope roughness --json``
FIGURE_KEYS = ("Sa_um", "Sq_um", "Sz_um", "Sp_um", "Sv_um", "Ssk", "Sku", "Sdq", "Sdr_percent", "dtc", "tamura")


# ============================================================================ the session in memory
@dataclass
class ScanSession:
    """A scan session as read from (or just written to) its folder.

    ``points`` (N, 3) mm in ``frame``; ``intensity`` (N,) raw stripe intensity or None; ``repaired``
    (N,) bool or None; ``heightmap`` a HeightMap (mm) or None when its file is unusable;
    ``repaired_mask`` (rows, cols) bool or None; ``report`` the report dict (see
    ``analyse_heightmap``) or None; ``s_best`` (rows, cols) float px (NaN = not evaluated) or None.
    ``problems``: what is missing or damaged, one sentence each (empty for a complete session).
    """

    folder: Path
    manifest: dict[str, Any]
    heightmap: HeightMap | None = None
    points: np.ndarray | None = None
    intensity: np.ndarray | None = None
    repaired: np.ndarray | None = None
    repaired_mask: np.ndarray | None = None
    report: dict[str, Any] | None = None
    s_best: np.ndarray | None = None
    problems: list[str] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return not self.problems

    @property
    def source(self) -> str:
        return str(self.manifest.get("source") or "")

    @property
    def created(self) -> str:
        return str(self.manifest.get("created") or "")

    @property
    def frame(self) -> str:
        return str(self.manifest.get("frame") or "")

    @property
    def summary(self) -> str:
        """One line such as "Sa 12.3 um, graded rough, 120 mm"."""
        return summary_text(self.report, self.heightmap)

    def can_show(self) -> list[str]:
        """What the Review page can still show with the parts that were read."""
        out = []
        if self.points is not None or self.heightmap is not None:
            out.append("3-D view")
        if self.heightmap is not None:
            out += ["height map", "export", "re-analysis"]
        if self.report is not None:
            out.append("report")
            if self.report.get("segments"):
                out.append("segment plot")
        return out

    def problem_text(self) -> str:
        """The problems and what can still be shown, for a message box or the CLI ('' when complete)."""
        if not self.problems:
            return ""
        shown = self.can_show()
        tail = f" Still shown: {', '.join(shown)}." if shown else " Nothing of it can be shown."
        return f"Scan session {self.folder}: " + " ".join(self.problems) + tail


# ============================================================================ analysis (report)
def _finite_or_none(v: Any) -> Any:
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    return v


def _json_clean(obj: Any) -> Any:
    """NaN / inf -> None (strict JSON), numpy scalars -> Python, recursively."""
    if isinstance(obj, dict):
        return {str(k): _json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_clean(obj.tolist())
    if isinstance(obj, Path):
        return str(obj)
    return _finite_or_none(obj)


def _resolve_grading(grading: Any, dx_mm: float, dy_mm: float, cutoff_mm: float,
                     source: str) -> tuple[Any, str, str]:
    """(GradingTable or None, file it came from, note on why there is no usable table or "").

    ``None`` picks, among the shipped tables (``resources/grading_*.json``), the one calibrated for
    the map's grid (``dx_mm`` x ``dy_mm``, ``cutoff_mm``); an explicit table or file is used as
    given and checked against the grid."""
    from core.surface.grading import select_table

    if grading is False:
        return None, "", ""
    if grading is None:
        from core.surface.grading_file import load_gradings

        tables, _problems = load_gradings()
        if not tables:
            return None, "", "Not graded: no grading file."
        try:
            t = select_table(tables, dx_mm, dy_mm, cutoff_mm, source=source)
        except CompatibilityError as exc:
            return tables[0], tables[0].source, f"Not graded: {exc}"
        return t, t.source, ""
    if isinstance(grading, (str, os.PathLike)):
        from core.surface.grading_file import load_grading

        table, where = load_grading(grading), str(grading)
    else:
        table, where = grading, ""
    try:
        table.check_compatible(dx_mm, float(cutoff_mm), source=source, spacing_y_mm=dy_mm)
    except CompatibilityError as exc:
        return table, where, f"Not graded: {exc}"
    return table, where, ""


def analyse_heightmap(
    heightmap: HeightMap,
    cutoff_mm: float = 0.8,
    grading: Any = None,
    segment_mm: float | None = None,
    x_range_mm: Any = "auto",
    source: str = "the scan",
    progress: Progress | None = None,
) -> dict[str, Any]:
    """The roughness report of a height map (mm, rows along the weld), from ``core.surface`` only.

    Whole map: Gaussian datum with cut-off ``cutoff_mm`` (edges cropped, missing points by
    normalised convolution), ISO 25178 parameters, DTC (F_crs, px^2.5) and Tamura (px) of the
    roughness surface (``core.surface.analysis.analyse_map``). Along the weld:
    ``core.surface.segments.segment_figures`` per ``segment_mm`` (default: the grading file's, else
    5 mm) on the bead crown (``x_range_mm="auto"``; ``None`` = all columns), graded by
    ``grading`` (a GradingTable, a grading file path, ``None`` = the shipped table calibrated for
    the map's grid, ``resources/grading_*.json``, ``False`` = no grades). Grades need the grading's spacing and cut-off; otherwise the report
    has no grade and ``grading.note`` says why.

    Overall ``grade`` = the roughest segment grade (a weld is as good as its worst stretch);
    a map too short for one segment is graded on its whole-map DTC (``grade_basis`` says which).

    Returns a JSON-ready dict, plus one array entry ``report["maps"]["s_best_px"]`` (rows, cols)
    of local coarseness per height-map cell (NaN where no segment evaluated it), which
    ``write_scan_session`` stores as ``s_best.npy``.
    """
    from core.surface.analysis import analyse_map, finite_fraction
    from core.surface.segments import segment_figures

    if not (isinstance(cutoff_mm, (int, float)) and math.isfinite(cutoff_mm) and cutoff_mm > 0):
        raise InputError(f"the cut-off must be a positive number of mm (got {cutoff_mm!r}); the usual value is 0.8.")
    table, grading_file, note = _resolve_grading(grading, heightmap.dx_mm, heightmap.dy_mm, float(cutoff_mm), source)
    grade_table = None if note else table
    seg_mm = float(segment_mm) if segment_mm is not None else (float(table.segment_mm) if table is not None else 5.0)

    report_progress(progress, 0.0, "roughness of the whole map")
    whole = analyse_map(heightmap, cutoff_mm=float(cutoff_mm), nan_policy="ignore", source=source)
    report_progress(progress, 0.6, "segments along the weld")
    segs = segment_figures(heightmap, segment_mm=seg_mm, cutoff_mm=float(cutoff_mm), x_range_mm=x_range_mm,
                           grading=grade_table, keep_maps=True)
    report_progress(progress, 0.9, "grading")

    s_best = np.full(heightmap.shape, np.nan)
    for f in segs:
        if f.s_best is not None:
            r0, r1 = f.rows
            c0, c1 = f.cols
            s_best[r0:r1, c0:c1] = f.s_best
    j = whole.as_json()
    figures = {k: j[k] for k in FIGURE_KEYS}
    labels = list(table.labels) if table is not None else []
    counts = {lab: 0 for lab in labels}
    for f in segs:
        if f.grade in counts:
            counts[f.grade] += 1
    graded = [f.grade for f in segs if f.grade is not None]
    grade, basis = None, ""
    if grade_table is not None:
        if graded:
            grade = max(graded, key=labels.index)
            basis = f"roughest of {len(graded)} segments"
        else:
            grade = grade_table.grade(whole.dtc.f_crs)
            basis = "whole-map DTC (no complete segment)" if grade is not None else ""
    ny, nx = heightmap.shape
    rep: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "kind": REPORT_KIND,
        "created": _now(),
        "cutoff_mm": float(cutoff_mm),
        "figures": figures,
        "units": {"Sa_um": "um", "Sq_um": "um", "Sz_um": "um", "Sp_um": "um", "Sv_um": "um", "Ssk": "1", "Sku": "1",
                  "Sdq": "1 (mm/mm)", "Sdr_percent": "%", "dtc": j["settings"]["dtc_unit"], "tamura": "px"},
        "settings": j["settings"],
        "valid_fraction": finite_fraction(heightmap.z_mm),
        "length_mm": (ny - 1) * heightmap.dy_mm,
        "width_mm": (nx - 1) * heightmap.dx_mm,
        "segment_mm": seg_mm,
        "x_range_mm": x_range_mm if not isinstance(x_range_mm, tuple) else list(x_range_mm),
        "segments": [dict(f.as_dict(), rows=list(f.rows), cols=list(f.cols)) for f in segs],
        "grade": grade,
        "grade_basis": basis,
        "grade_counts": counts,
        "grading": {
            "file": grading_file,
            "labels": labels,
            "feature": table.primary.feature if table is not None else "",
            "thresholds": list(table.primary.thresholds) if table is not None else [],
            "spacing_mm": table.spacing_mm if table is not None else None,
            "spacing_y_mm": table.spacing_y_mm if table is not None else None,
            "cutoff_mm": table.cutoff_mm if table is not None else None,
            "applied": grade_table is not None,
            "note": note,
        },
    }
    rep = _json_clean(rep)
    rep["maps"] = {"s_best_px": s_best}
    report_progress(progress, 1.0, "done")
    return rep


def summary_text(report: dict[str, Any] | None, heightmap: HeightMap | None = None) -> str:
    """One line for lists and the catalog: "Sa 12.3 um, graded rough, 120 mm"."""
    length = None
    if report is not None and report.get("length_mm") is not None:
        length = float(report["length_mm"])
    elif heightmap is not None:
        length = (heightmap.shape[0] - 1) * heightmap.dy_mm
    tail = f", {length:.0f} mm" if length is not None else ""
    if report is None:
        return "not analysed" + tail
    sa = (report.get("figures") or {}).get("Sa_um")
    sa_text = f"Sa {sa:.1f} um" if isinstance(sa, (int, float)) else "Sa -"
    g = report.get("grade")
    return f"{sa_text}, {'graded ' + g if g else 'not graded'}{tail}"


def catalog_summary(session: ScanSession) -> dict[str, Any]:
    """The catalog row's summary object of a scan session (JSON)."""
    rep = session.report or {}
    fig = rep.get("figures") or {}
    hm = session.heightmap
    out = {
        "format": FORMAT, "text": session.summary, "source": session.source, "frame": session.frame,
        "Sa_um": fig.get("Sa_um"), "grade": rep.get("grade"), "cutoff_mm": rep.get("cutoff_mm"),
        "points": int(len(session.points)) if session.points is not None else
        int((session.manifest.get("counts") or {}).get("points") or 0),
    }
    if hm is not None:
        out.update(length_mm=(hm.shape[0] - 1) * hm.dy_mm, width_mm=(hm.shape[1] - 1) * hm.dx_mm,
                   shape=list(hm.shape), spacing_mm=[hm.dx_mm, hm.dy_mm])
    return _json_clean(out)


# ============================================================================ PLY with a repaired flag
def ply_bytes(points: np.ndarray, intensity: np.ndarray | None = None, repaired: np.ndarray | None = None,
              frame: str = "sensor") -> bytes:
    """points.ply: binary little-endian PLY, double x y z (mm), optional float intensity and uchar
    repaired (0/1), header comments for the frame (``core.io.pointcloud.encode_ply``)."""
    extra = None if repaired is None else {"repaired": np.asarray(repaired).reshape(-1).astype(bool)}
    return encode_ply(points, intensity, extra=extra,
                      comments=(f"frame {frame}", "weldscope-scan points (repaired: 1 = filled in)"))


def read_points_ply(path: str | Path) -> dict[str, np.ndarray]:
    """{"points": (N, 3), and every other vertex property by name} of points.ply (``core.io.pointcloud.read_ply``).

    Raises InputError naming the file and the problem (not a PLY, truncated, no x/y/z).
    """
    return read_ply(path)


# ============================================================================ writing
def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _npy_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def _calibrations(calibrations: Mapping[str, Any] | Sequence[Any] | None) -> dict[str, str]:
    if not calibrations:
        return {}
    if isinstance(calibrations, Mapping):
        return {str(k): str(Path(v).resolve()) for k, v in calibrations.items() if v}
    out: dict[str, str] = {}
    for v in calibrations:
        key = Path(v).stem
        while key in out:
            key += "_"
        out[key] = str(Path(v).resolve())
    return out


def _check_folder(folder: Path) -> None:
    m = folder / MANIFEST
    if m.exists():
        try:
            fmt = json.loads(m.read_text(encoding="utf-8")).get("format")
        except (OSError, ValueError, AttributeError):
            fmt = FORMAT  # a damaged scan manifest is replaced
        if fmt != FORMAT:
            raise InputError(f"{folder} already holds a '{fmt}' session (manifest.json); choose another folder for "
                             f"the scan.")


def _split_report(report: dict[str, Any] | None) -> tuple[dict[str, Any] | None, np.ndarray | None]:
    if report is None:
        return None, None
    rep = dict(report)
    maps = rep.pop("maps", None) or {}
    s_best = maps.get("s_best_px") if isinstance(maps, dict) else None
    return _json_clean(rep), (None if s_best is None else np.asarray(s_best, np.float32))


def write_scan_session(
    folder: str | os.PathLike,
    heightmap: HeightMap,
    points: np.ndarray | None = None,
    repaired: np.ndarray | None = None,
    report: dict[str, Any] | None = None,
    source: str = "",
    calibrations: Mapping[str, Any] | Sequence[Any] | None = None,
    frame: str = "sensor",
    intensity: np.ndarray | None = None,
    repaired_mask: np.ndarray | None = None,
    catalog: Any = None,
    analyse: bool = False,
    cutoff_mm: float = 0.8,
    grading: Any = None,
    notes: str = "",
    created: str | None = None,
    progress: Progress | None = None,
) -> ScanSession:
    """Write a scan session folder (format v1) and index it in ``catalog``; returns the session.

    Args:
        folder: the session folder (created; one that holds another kind of session is refused).
        heightmap: the scan's height map (mm, rows along the travel y, NaN = not measured).
        points: (N, 3) point cloud, mm, in ``frame``; None writes no points.ply.
        repaired: (N,) bool per point, True where the lost-data repair filled the point in.
        report: a report from ``analyse_heightmap`` (its ``maps`` go to s_best.npy); None: no
            report, unless ``analyse`` is True, which runs ``analyse_heightmap(heightmap,
            cutoff_mm, grading)`` here (an analysis error is stored in the manifest, the scan is
            still written).
        source: the live source or recording the scan came from ("sim:cell", "replay:DIR",
            "camera:0", "import:FILE").
        calibrations: calibration files used, {"camera": path, "light_plane": path, ...}.
        frame: frame of the points and the height map: "sensor", "base" or "workpiece".
        intensity: (N,) stripe intensity per point (raw DN) when known.
        repaired_mask: (rows, cols) bool, repaired cells of the height map.
        catalog: a ``core.io.catalog.Catalog`` or the path of catalog.sqlite; None: not indexed.
    Each file is written atomically; the manifest last.
    """
    folder = Path(folder)
    if not isinstance(heightmap, HeightMap):
        raise InputError("a scan session needs its height map (core.surface.heightmap.HeightMap).")
    if frame not in FRAMES:
        raise InputError(f"unknown frame '{frame}' for the scan points; use one of {', '.join(FRAMES)}.")
    pts = None
    if points is not None:
        pts = np.asarray(points, np.float64).reshape(-1, 3)
        for name, arr in (("intensity", intensity), ("repaired", repaired)):
            if arr is not None and np.asarray(arr).reshape(-1).size != len(pts):
                raise InputError(f"{name} has {np.asarray(arr).size} values for {len(pts)} points.")
    elif intensity is not None or repaired is not None:
        raise InputError("per-point intensity or repaired flags need the points; pass points= as well.")
    mask = None
    if repaired_mask is not None:
        mask = np.asarray(repaired_mask).astype(bool)
        if mask.shape != heightmap.shape:
            raise InputError(f"repaired_mask is {mask.shape}, the height map {heightmap.shape}; they must match.")
    analysis_error = ""
    if report is None and analyse:
        try:
            report = analyse_heightmap(heightmap, cutoff_mm=cutoff_mm, grading=grading, source=str(folder),
                                       progress=progress)
        except WeldscopeError as exc:
            if isinstance(exc, Cancelled):
                raise
            analysis_error = str(exc)
    rep, s_best = _split_report(report)
    if s_best is not None and s_best.shape != heightmap.shape:
        raise InputError(f"the report's S_best map is {s_best.shape}, the height map {heightmap.shape}.")

    _check_folder(folder)
    folder.mkdir(parents=True, exist_ok=True)
    files: dict[str, str | None] = {"points": None, "heightmap": HEIGHTMAP, "heightmap_meta": HEIGHTMAP_META,
                                    "repaired_mask": None, "report": None, "s_best": None}
    if pts is not None:
        write_bytes_atomic(folder / POINTS, ply_bytes(pts, intensity, repaired, frame))
        files["points"] = POINTS
    write_heightmap(folder / HEIGHTMAP, heightmap, comment=f"weldscope-scan height map, {frame} frame")
    if mask is not None:
        write_bytes_atomic(folder / REPAIRED_MASK, _npy_bytes(mask))
        files["repaired_mask"] = REPAIRED_MASK
    if s_best is not None:
        write_bytes_atomic(folder / S_BEST, _npy_bytes(s_best))
        files["s_best"] = S_BEST
    if rep is not None:
        write_json_atomic(folder / REPORT, rep)
        files["report"] = REPORT
    # parts of an earlier session in this folder that this one does not have
    for key, name in (("points", POINTS), ("repaired_mask", REPAIRED_MASK), ("report", REPORT), ("s_best", S_BEST)):
        if files[key] is None and (folder / name).exists():
            (folder / name).unlink()

    ny, nx = heightmap.shape
    rep_arr = None if repaired is None else np.asarray(repaired).reshape(-1).astype(bool)
    counts = {
        "points": 0 if pts is None else int(len(pts)),
        "repaired_points": None if rep_arr is None else int(rep_arr.sum()),
        "heightmap_rows": int(ny), "heightmap_cols": int(nx),
        "heightmap_valid": int(np.isfinite(heightmap.z_mm).sum()),
        "repaired_cells": None if mask is None else int(mask.sum()),
        "segments": None if rep is None else len(rep.get("segments") or []),
    }
    manifest = {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "created": created or _now(),
        "software": "weldscope",
        "source": str(source or ""),
        "calibrations": _calibrations(calibrations),
        "units": "mm",
        "frame": frame,
        "frame_description": FRAME_TEXT[frame],
        "counts": counts,
        "heightmap": {"dx_mm": heightmap.dx_mm, "dy_mm": heightmap.dy_mm, "x0_mm": heightmap.x0_mm,
                      "y0_mm": heightmap.y0_mm, "rows": "y", "length_mm": (ny - 1) * heightmap.dy_mm,
                      "width_mm": (nx - 1) * heightmap.dx_mm},
        "files": files,
        "summary": summary_text(rep, heightmap),
        "analysis_error": analysis_error or None,
        "notes": notes,
    }
    write_json_atomic(folder / MANIFEST, _json_clean(manifest))
    session = ScanSession(folder=folder.resolve(), manifest=manifest, heightmap=heightmap, points=pts,
                          intensity=None if intensity is None else np.asarray(intensity, np.float64).reshape(-1),
                          repaired=rep_arr, repaired_mask=mask, report=rep,
                          s_best=None if s_best is None else s_best.astype(np.float64))
    if catalog is not None:
        index_scan_session(session, catalog)
    return session


def _as_catalog(catalog: Any):
    from core.io.catalog import Catalog

    return catalog if isinstance(catalog, Catalog) else Catalog(catalog)


def index_scan_session(session: ScanSession | str | os.PathLike, catalog: Any) -> int:
    """Index a scan session (object or folder) in ``catalog`` (Catalog or path) as kind "scan"; its id."""
    if not isinstance(session, ScanSession):
        session = open_scan_session(session)
    return _as_catalog(catalog).add(CATALOG_KIND, session.folder, created=session.created or None,
                                    summary=catalog_summary(session))


def save_report(folder: str | os.PathLike, report: dict[str, Any], catalog: Any = None) -> ScanSession:
    """Replace the report (and S_best map) of an existing session (e.g. after re-analysis at another cut-off).

    Updates the manifest's files, counts and summary, and the catalog entry when ``catalog`` is given.
    """
    folder = Path(folder)
    session = open_scan_session(folder)
    rep, s_best = _split_report(report)
    shape = session.heightmap.shape if session.heightmap is not None else None
    if s_best is not None and shape is not None and s_best.shape != shape:
        raise InputError(f"the report's S_best map is {s_best.shape}, the height map {shape}.")
    files = dict(session.manifest.get("files") or {})
    if s_best is not None:
        write_bytes_atomic(folder / S_BEST, _npy_bytes(s_best))
        files["s_best"] = S_BEST
    elif (folder / S_BEST).exists():
        (folder / S_BEST).unlink()
        files["s_best"] = None
    write_json_atomic(folder / REPORT, rep)
    files["report"] = REPORT
    manifest = dict(session.manifest)
    if manifest.get("format") != FORMAT:   # the manifest was missing or damaged: rebuild the essentials
        manifest.update(format=FORMAT, schema_version=SCHEMA_VERSION, created=manifest.get("created") or _now(),
                        units="mm")
    manifest["files"] = files
    counts = dict(manifest.get("counts") or {})
    counts["segments"] = len(rep.get("segments") or [])
    manifest["counts"] = counts
    manifest["summary"] = summary_text(rep, session.heightmap)
    manifest["analysis_error"] = None
    manifest["reanalysed"] = _now()
    write_json_atomic(folder / MANIFEST, _json_clean(manifest))
    session.manifest, session.report = manifest, rep
    session.s_best = None if s_best is None else s_best.astype(np.float64)
    session.problems = [p for p in session.problems if REPORT not in p and S_BEST not in p and MANIFEST not in p]
    if catalog is not None:
        index_scan_session(session, catalog)
    return session


# ============================================================================ reading
def is_scan_session(folder: str | os.PathLike) -> bool:
    """True when ``folder`` holds a manifest of format "weldscope-scan" (reads the manifest only)."""
    try:
        m = json.loads((Path(folder) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(m, dict) and m.get("format") == FORMAT


def read_manifest(folder: str | os.PathLike) -> dict[str, Any]:
    """The manifest of a scan session; InputError / CompatibilityError with the reason otherwise."""
    folder = Path(folder)
    m = folder / MANIFEST
    try:
        d = json.loads(m.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{folder} is not a Weldscope scan session: it has no {MANIFEST}.") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"{m} is damaged ({exc}); the scan's other files may still be readable.") from None
    if not isinstance(d, dict):
        raise InputError(f"{m} is damaged (not a JSON object).")
    if d.get("format") != FORMAT:
        what = d.get("format") or "unknown"
        raise InputError(f"{folder} is not a scan session: its manifest is of format '{what}'"
                         + (" (a recording: replay it in Inspect)." if what == "weldscope-recording" else "."))
    v = d.get("schema_version")
    if not isinstance(v, int):
        raise InputError(f"{m} has no valid schema_version.")
    if v > SCHEMA_VERSION:
        raise CompatibilityError(f"the scan session {folder} was written by a newer Weldscope (scan format version "
                                 f"{v}; this version reads {SCHEMA_VERSION}). Update Weldscope to open it.")
    return d


def open_scan_session(folder: str | os.PathLike, strict: bool = False, load_points: bool = True) -> ScanSession:
    """Read a scan session folder.

    Missing or damaged parts do not stop the reading: each becomes a sentence in
    ``session.problems`` and ``session.problem_text()`` adds what can still be shown. Raised:
    InputError when the folder does not exist, holds another kind of session, or nothing of it is
    readable; CompatibilityError for a newer format version; with ``strict=True`` InputError for
    any problem (the message lists them all).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"scan session folder {folder} does not exist" + (" (it is a file)." if folder.exists() else "."))
    problems: list[str] = []
    try:
        manifest = read_manifest(folder)
    except CompatibilityError:
        raise
    except InputError as exc:
        if (folder / MANIFEST).exists() and "is not a scan session" in str(exc):
            raise
        if not any((folder / n).exists() for n in (HEIGHTMAP, POINTS, REPORT)):
            raise InputError(f"{folder} is not a Weldscope scan session: "
                             + ("it has no manifest.json, heightmap.npy, points.ply or report.json."
                                if not (folder / MANIFEST).exists() else f"{exc} No other part of a scan is there."))
        problems.append(str(exc) if (folder / MANIFEST).exists()
                        else f"{MANIFEST} is missing (the scan was not saved completely).")
        manifest = {}
    files = manifest.get("files") or {}
    if manifest and "files" in manifest:
        def expected(key: str, name: str) -> bool:
            return files.get(key) == name
    else:  # no manifest, or one without its list of files: take what is on disk
        def expected(key: str, name: str) -> bool:
            return (folder / name).exists()
    s = ScanSession(folder=folder.resolve(), manifest=manifest)
    hm_info = manifest.get("heightmap") or {}
    counts = manifest.get("counts") or {}

    # height map
    if expected("heightmap", HEIGHTMAP) or not manifest:
        p = folder / HEIGHTMAP
        if not p.exists():
            problems.append(f"{HEIGHTMAP} is missing, so the height map, its export and re-analysis are not available.")
        else:
            try:
                if (folder / HEIGHTMAP_META).exists():
                    s.heightmap = read_heightmap(p)
                elif hm_info.get("dx_mm") and hm_info.get("dy_mm"):
                    z = read_heightmap(p, spacing_mm=1.0).z_mm
                    s.heightmap = HeightMap(z, hm_info["dx_mm"], hm_info["dy_mm"], hm_info.get("x0_mm", 0.0),
                                            hm_info.get("y0_mm", 0.0), meta={"source": str(p)})
                    problems.append(f"{HEIGHTMAP_META} is missing; the spacing was taken from {MANIFEST}.")
                else:
                    problems.append(f"{HEIGHTMAP_META} (the height map's spacing) is missing, so the height map "
                                    f"cannot be used.")
            except InputError as exc:
                problems.append(f"The height map cannot be read: {exc}")
                s.heightmap = None
            if s.heightmap is not None and counts.get("heightmap_rows") is not None:
                exp = (counts.get("heightmap_rows"), counts.get("heightmap_cols"))
                if tuple(s.heightmap.shape) != tuple(exp):
                    problems.append(f"{HEIGHTMAP} is {s.heightmap.shape[0]} x {s.heightmap.shape[1]} points but the "
                                    f"manifest says {exp[0]} x {exp[1]}; it may belong to another scan.")

    # points
    if expected("points", POINTS) and load_points:
        p = folder / POINTS
        if not p.exists():
            problems.append(f"{POINTS} (the point cloud) is missing; the 3-D view shows the height map's grid instead.")
        else:
            try:
                d = read_points_ply(p)
                s.points = d["points"]
                s.intensity = d.get("intensity")
                if d.get("repaired") is not None:
                    s.repaired = d["repaired"] > 0.5
                n = counts.get("points")
                if n is not None and n != len(s.points):
                    problems.append(f"{POINTS} holds {len(s.points)} points but the manifest says {n}.")
            except InputError as exc:
                problems.append(f"{POINTS} is damaged: {exc} The 3-D view shows the height map's grid instead.")
                s.points = s.intensity = s.repaired = None

    # repaired mask
    if expected("repaired_mask", REPAIRED_MASK):
        p = folder / REPAIRED_MASK
        m = _load_npy(p, problems, "the repaired cells are not marked")
        if m is not None:
            if s.heightmap is not None and m.shape != s.heightmap.shape:
                problems.append(f"{REPAIRED_MASK} is {m.shape}, the height map {s.heightmap.shape}; not used.")
            else:
                s.repaired_mask = m.astype(bool)

    # report
    if expected("report", REPORT):
        p = folder / REPORT
        if not p.exists():
            problems.append(f"{REPORT} is missing; re-analyse the scan to rebuild it.")
        else:
            try:
                rep = json.loads(p.read_text(encoding="utf-8"))
                if not isinstance(rep, dict) or rep.get("kind") != REPORT_KIND or not isinstance(rep.get("figures"), dict):
                    raise ValueError("not a scan report")
                if int(rep.get("schema_version", 0)) > SCHEMA_VERSION:
                    problems.append(f"{REPORT} was written by a newer Weldscope; re-analyse to see the figures.")
                else:
                    s.report = rep
            except (OSError, UnicodeDecodeError, ValueError, TypeError) as exc:
                problems.append(f"{REPORT} is damaged ({exc}); re-analyse the scan to rebuild it.")
    elif manifest.get("analysis_error"):
        problems.append(f"The scan was not analysed: {manifest['analysis_error']}")

    # S_best map
    if expected("s_best", S_BEST):
        m = _load_npy(folder / S_BEST, problems, "the 3-D view cannot be coloured by local coarseness")
        if m is not None:
            if s.heightmap is not None and m.shape != s.heightmap.shape:
                problems.append(f"{S_BEST} is {m.shape}, the height map {s.heightmap.shape}; not used.")
            else:
                s.s_best = m.astype(np.float64)

    s.problems = problems
    if s.heightmap is None and s.points is None and s.report is None:
        raise InputError(f"Nothing of the scan session {folder} can be read: " + " ".join(problems))
    if strict and problems:
        raise InputError(s.problem_text())
    return s


def _load_npy(p: Path, problems: list[str], consequence: str) -> np.ndarray | None:
    if not p.exists():
        problems.append(f"{p.name} is missing; {consequence}.")
        return None
    try:
        a = np.load(p, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        problems.append(f"{p.name} is damaged ({exc}); {consequence}.")
        return None
    if a.ndim != 2:
        problems.append(f"{p.name} is not a 2-D map (shape {a.shape}); {consequence}.")
        return None
    return a


# ============================================================================ folders and import
def _slug(text: str) -> str:
    s = re.sub(r"[^A-Za-z0-9._-]+", "-", str(text)).strip("-.")
    return (s or "scan")[:40]


def new_scan_folder(data_dir: str | os.PathLike, label: str = "scan") -> Path:
    """A new, unused folder ``<data_dir>/scans/<YYYYmmdd-HHMMSS>_<label>`` (not created)."""
    base = Path(data_dir) / "scans"
    stem = f"{datetime.now().strftime('%Y%m%d-%H%M%S')}_{_slug(label)}"
    p = base / stem
    k = 2
    while p.exists():
        p = base / f"{stem}-{k}"
        k += 1
    return p


def import_heightmap_file(
    path: str | os.PathLike,
    folder: str | os.PathLike,
    spacing_mm: float | None = None,
    cutoff_mm: float = 0.8,
    grading: Any = None,
    catalog: Any = None,
    progress: Progress | None = None,
) -> ScanSession:
    """A height-map file (.npy + side .json, .csv, .x3p; ``core.io.heightmap_files``) as a new scan
    session in ``folder``, analysed (report, segments, grade) and indexed in ``catalog``.

    ``folder`` must not exist yet or be empty. Analysis errors (a map too small for the cut-off)
    are raised: an import that cannot be analysed is not worth storing silently.
    """
    src = Path(path)
    folder = Path(folder)
    if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
        raise InputError(f"{folder} already exists and is not empty; choose a new folder for the imported scan.")
    report_progress(progress, 0.0, f"reading {src.name}")
    hm = read_heightmap(src, spacing_mm=spacing_mm)
    rep = analyse_heightmap(hm, cutoff_mm=cutoff_mm, grading=grading, source=str(src), progress=None)
    report_progress(progress, 0.8, "writing the scan session")
    s = write_scan_session(folder, hm, report=rep, source=f"import:{src.resolve()}", frame="unknown",
                           catalog=catalog, notes=f"imported from {src.name}")
    report_progress(progress, 1.0, "done")
    return s
