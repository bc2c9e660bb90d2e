"""Loading a scan session for the Review page (no Qt: runs in a worker thread).

``load_scan_view(folder)`` opens the session (``core.io.scan_session``), analyses it when it has no
report yet (and stores that report), and prepares everything the page paints: display points
(subsampled to at most ``max_points``) with their height, local coarseness and repaired flag,
and the height map as a BGR image with the weld running left to right. The GUI thread then only
hands arrays to the views.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from core.errors import WeldscopeError
from core.io.scan_session import ScanSession, analyse_heightmap, open_scan_session, save_report
from core.progress import Progress, report as report_progress

MAX_DISPLAY_POINTS = 300_000
NAN_BGR = (58, 52, 48)          #: height-map cells not measured (dark grey)
REPAIRED_BGR = (48, 48, 255)    #: repaired cells (red, as the repaired points in 3-D)


@dataclass
class ScanViewData:
    """What the Review page shows of one scan session."""

    session: ScanSession
    xyz: np.ndarray                       #: (M, 3) mm display points (subsampled)
    height: np.ndarray                    #: (M,) mm, z of the display points
    coarseness: np.ndarray | None         #: (M,) S_best px (NaN = not evaluated) or None
    repaired: np.ndarray                  #: (M,) bool
    points_from: str                      #: "point cloud" or "height map"
    n_points_total: int
    image_bgr: np.ndarray | None          #: height map, transposed: columns along the weld (y), rows across (x)
    height_range_mm: tuple[float, float] | None
    notes: list[str] = field(default_factory=list)   #: things done while loading (e.g. analysed now)

    @property
    def report(self) -> dict[str, Any] | None:
        return self.session.report


def _stride_for(n: int, max_points: int) -> int:
    return max(1, int(np.ceil(n / max(1, max_points))))


def _grid_lookup(hm, grid: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """Value of ``grid`` (height-map shape) at the cell holding each point (NaN outside)."""
    j = np.floor((xyz[:, 0] - hm.x0_mm) / hm.dx_mm + 0.5).astype(np.int64)
    i = np.floor((xyz[:, 1] - hm.y0_mm) / hm.dy_mm + 0.5).astype(np.int64)
    ok = (i >= 0) & (i < grid.shape[0]) & (j >= 0) & (j < grid.shape[1])
    out = np.full(len(xyz), np.nan)
    out[ok] = grid[i[ok], j[ok]]
    return out


def heightmap_image(z_mm: np.ndarray, repaired_mask: np.ndarray | None = None) -> tuple[np.ndarray, tuple[float, float] | None]:
    """BGR uint8 image of a height map (viridis over the 1st..99th percentile of the heights), NaN dark
    grey, repaired cells red; transposed so the weld (rows, y) runs left to right."""
    z = np.asarray(z_mm, float)
    ok = np.isfinite(z)
    img = np.empty(z.shape + (3,), np.uint8)
    img[:] = NAN_BGR
    rng = None
    if ok.any():
        lo, hi = (float(v) for v in np.percentile(z[ok], [1, 99]))
        if hi <= lo:
            hi = lo + 1e-6
        rng = (lo, hi)
        g = np.zeros(z.shape, np.uint8)
        g[ok] = np.clip((z[ok] - lo) / (hi - lo) * 255.0, 0, 255).astype(np.uint8)
        col = cv2.applyColorMap(g, cv2.COLORMAP_VIRIDIS)
        img[ok] = col[ok]
    if repaired_mask is not None:
        img[np.asarray(repaired_mask, bool)] = REPAIRED_BGR
    return np.ascontiguousarray(img.transpose(1, 0, 2)), rng


def build_view_data(session: ScanSession, max_points: int = MAX_DISPLAY_POINTS, notes: list[str] | None = None) -> ScanViewData:
    """Display arrays of an opened session (see ``ScanViewData``)."""
    hm = session.heightmap
    if session.points is not None and len(session.points):
        pts = session.points
        n_total = len(pts)
        st = _stride_for(n_total, max_points)
        idx = np.arange(0, n_total, st)
        xyz = pts[idx]
        rep = session.repaired[idx] if session.repaired is not None else (
            _grid_lookup(hm, session.repaired_mask.astype(float), xyz) > 0.5
            if hm is not None and session.repaired_mask is not None else np.zeros(len(xyz), bool))
        coarse = _grid_lookup(hm, session.s_best, xyz) if hm is not None and session.s_best is not None else None
        src = "point cloud"
    elif hm is not None:
        ny, nx = hm.shape
        n_total = int(np.isfinite(hm.z_mm).sum())
        st = max(1, int(np.ceil(np.sqrt(ny * nx / max(1, max_points)))))
        rows, cols = np.arange(0, ny, st), np.arange(0, nx, st)
        Z = hm.z_mm[np.ix_(rows, cols)]
        X, Y = np.meshgrid(hm.x_mm[cols], hm.y_mm[rows])
        ok = np.isfinite(Z)
        xyz = np.column_stack([X[ok], Y[ok], Z[ok]])
        rep = (session.repaired_mask[np.ix_(rows, cols)][ok] if session.repaired_mask is not None
               else np.zeros(len(xyz), bool))
        coarse = session.s_best[np.ix_(rows, cols)][ok] if session.s_best is not None else None
        src = "height map"
    else:
        xyz, rep, coarse, src, n_total = np.zeros((0, 3)), np.zeros(0, bool), None, "nothing", 0
    xyz = np.asarray(xyz, float)
    fin = np.isfinite(xyz).all(axis=1)
    if not fin.all():
        xyz, rep = xyz[fin], np.asarray(rep)[fin]
        coarse = None if coarse is None else coarse[fin]
    image, zr = heightmap_image(hm.z_mm, session.repaired_mask) if hm is not None else (None, None)
    return ScanViewData(session=session, xyz=xyz, height=xyz[:, 2].copy(), coarseness=coarse,
                        repaired=np.asarray(rep, bool), points_from=src, n_points_total=int(n_total),
                        image_bgr=image, height_range_mm=zr, notes=list(notes or []))


def load_scan_view(folder: str | Path, catalog_path: str | Path | None = None, max_points: int = MAX_DISPLAY_POINTS,
                   progress: Progress | None = None) -> ScanViewData:
    """Open a scan session, analyse it if it has no report (stored in the session when possible)."""
    report_progress(progress, 0.0, "reading the scan")
    s = open_scan_session(folder)
    notes: list[str] = []
    if s.report is None and s.heightmap is not None:
        report_progress(progress, 0.3, "analysing")
        try:
            rep = analyse_heightmap(s.heightmap, source=str(folder))
        except WeldscopeError as exc:
            notes.append(f"The scan cannot be analysed: {exc}")
        else:
            try:
                s = save_report(folder, rep, catalog=catalog_path)
                notes.append("The stored report was missing or unreadable; the scan was analysed now and the report saved.")
            except (WeldscopeError, OSError) as exc:
                s.s_best = np.asarray(rep["maps"]["s_best_px"], float)
                s.report = {k: v for k, v in rep.items() if k != "maps"}
                notes.append(f"Analysed now, but the report could not be saved ({exc}).")
    report_progress(progress, 0.8, "preparing the views")
    return build_view_data(s, max_points, notes)


def reanalyse(folder: str | Path, cutoff_mm: float, catalog_path: str | Path | None = None,
              max_points: int = MAX_DISPLAY_POINTS, progress: Progress | None = None) -> ScanViewData:
    """Analyse the session's height map again at ``cutoff_mm``, save the report, and rebuild the views."""
    s = open_scan_session(folder)
    if s.heightmap is None:
        raise WeldscopeError(s.problem_text() or f"{folder} has no usable height map to analyse.")
    report_progress(progress, 0.05, f"analysing at a {cutoff_mm:g} mm cut-off")
    rep = analyse_heightmap(s.heightmap, cutoff_mm=cutoff_mm, source=str(folder))
    s = save_report(folder, rep, catalog=catalog_path)
    return build_view_data(s, max_points, [f"Re-analysed with a {cutoff_mm:g} mm cut-off; report saved."])


def export_heightmap(session: ScanSession, path: str | Path) -> Path:
    """Write the session's height map as .x3p / .csv / .npy (by the suffix)."""
    from core.io.heightmap_files import write_heightmap

    if session.heightmap is None:
        raise WeldscopeError(session.problem_text() or "this scan has no usable height map to export.")
    return write_heightmap(path, session.heightmap, comment=f"weldscope scan {session.folder.name}, {session.source}")
