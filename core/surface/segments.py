"""Roughness figures segment by segment along the weld, in batch and as the scan grows.

The scan's rows run along the weld (y). A segment is ``segment_mm`` of travel. For each
segment the Gaussian datum is computed on the segment's rows plus ``m`` rows of context on each
side, where m is the datum kernel's half-width (0.75 lambda_c), so segment borders are not edge
effects; only the very first rows of a scan (and the last) lack context and are cropped
(Eq. 4). Columns are cropped by m as well, then restricted to ``x_range_mm`` (e.g. the bead
crown; ``"auto"`` finds the bead). The segment's figures (Sa, Sq, DTC F_crs, Tamura, grade) and
its per-pixel S_best map follow.

Low delay: ``SegmentAnalyzer`` takes rows as they are scanned and returns a segment's figures as
soon as the m rows after it have arrived, i.e. 0.75 lambda_c (0.6 mm of travel) after the
segment's end. Missing points (NaN, lost stripe data not repaired) are allowed: the datum uses
normalised convolution and the figures use the valid points; ``valid_fraction`` reports how much
was measured.

Grades: only from a grading table calibrated on the scan's grid (x and y spacing) and cut-off
(DTC counts pixels). With any other table the figures are computed but ``grade`` stays None, and
``SegmentAnalyzer.grading_note`` says why - a grade from the wrong table would look valid and
be wrong.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.surface.datum import DEFAULT_CUTOFF_MM, DEFAULT_TRUNCATE, gaussian_datum, gaussian_weights
from core.surface.dtc import DEFAULT_GAMMA, DEFAULT_LMAX, dtc
from core.surface.grading import GradingTable
from core.surface.heightmap import HeightMap
from core.surface.params import height_parameters
from core.surface.tamura import tamura_coarseness

#: A segment with less than this share of measured points gets no figures.
MIN_VALID_FRACTION = 0.5


@dataclass
class SegmentFigures:
    index: int
    y0_mm: float
    y1_mm: float
    Sa_um: float
    Sq_um: float
    Sz_um: float
    dtc: float
    tamura: float
    grade: str | None
    valid_fraction: float
    rows: tuple[int, int]               #: rows of the scan the figures cover (evaluation area)
    cols: tuple[int, int]               #: columns of the scan the figures cover
    s_best: np.ndarray | None = field(default=None, repr=False)   #: DTC S_best map (px) of the area

    def as_dict(self) -> dict:
        return {"index": self.index, "y0_mm": self.y0_mm, "y1_mm": self.y1_mm, "Sa_um": self.Sa_um,
                "Sq_um": self.Sq_um, "Sz_um": self.Sz_um, "dtc": self.dtc, "tamura": self.tamura,
                "grade": self.grade, "valid_fraction": self.valid_fraction}


def auto_bead_columns(z: np.ndarray, margin_cols: int = 0) -> tuple[int, int]:
    """Columns of the bead crown: where the column median rises above the higher plate by more than
    50 % of the bead's height over it (plates = medians of the outer 15 % of columns on each side,
    so a lap joint's upper plate is not taken for bead), shrunk by ``margin_cols``."""
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(z, axis=0)
    med = np.where(np.isfinite(med), med, -np.inf)
    nx = med.size
    edge = max(1, int(0.15 * nx))
    left, right = med[:edge][np.isfinite(med[:edge])], med[-edge:][np.isfinite(med[-edge:])]
    if left.size == 0 or right.size == 0:
        return 0, nx
    plate = max(float(np.median(left)), float(np.median(right)))
    top = np.nanmax(med)
    if not np.isfinite(top) or top - plate < 1e-3:
        return 0, nx
    on = np.flatnonzero(med > plate + 0.5 * (top - plate))
    a, b = int(on[0]) + margin_cols, int(on[-1]) + 1 - margin_cols
    return (a, b) if b - a >= 8 else (int(on[0]), int(on[-1]) + 1)


def _figures_for(
    z_block: np.ndarray, dx: float, dy: float, eval_rows: tuple[int, int], row_offset: int, cols: tuple[int, int] | None,
    cutoff_mm: float, lmax: int, gamma: float, grading: GradingTable | None, index: int, y0_scan: float,
    keep_map: bool,
) -> SegmentFigures | None:
    """Figures of rows eval_rows (scan indices) using the block z_block (which starts at scan row row_offset)."""
    d = gaussian_datum(HeightMap(z_block, dx, dy), cutoff_mm, edge="crop", nan_policy="ignore",
                       source=f"segment {index + 1}")
    my, mx = d.margin_px
    r = d.roughness.z_mm
    # rows of r are block rows my.., i.e. scan rows row_offset + my ..
    r0 = max(eval_rows[0] - (row_offset + my), 0)
    r1 = min(eval_rows[1] - (row_offset + my), r.shape[0])
    if r1 - r0 < 4:
        return None
    c0, c1 = (0, r.shape[1]) if cols is None else (max(cols[0] - mx, 0), min(cols[1] - mx, r.shape[1]))
    if c1 - c0 < 4:
        return None
    area = r[r0:r1, c0:c1]
    valid = float(np.isfinite(area).mean())
    sr = (row_offset + my + r0, row_offset + my + r1)
    sc = (mx + c0, mx + c1)
    y0 = y0_scan + sr[0] * dy
    y1 = y0_scan + sr[1] * dy
    if valid < MIN_VALID_FRACTION:
        nan = float("nan")
        return SegmentFigures(index, y0, y1, nan, nan, nan, nan, nan, None, valid, sr, sc, None)
    sa, sq, sz, *_ = height_parameters(area)
    a_um = area * 1e3
    dres = dtc(a_um, lmax=lmax, gamma=gamma)
    tam = tamura_coarseness(a_um)
    g = grading.grade(dres.f_crs) if grading is not None else None
    return SegmentFigures(index, y0, y1, sa * 1e3, sq * 1e3, sz * 1e3, dres.f_crs, tam.f_crs, g, valid, sr, sc,
                          dres.s_best if keep_map else None)


def _resolve_cols(z: np.ndarray, x_mm: np.ndarray, x_range_mm, margin_cols: int) -> tuple[int, int] | None:
    if x_range_mm is None:
        return None
    if isinstance(x_range_mm, str):
        if x_range_mm != "auto":
            raise ValueError("x_range_mm must be None, 'auto' or (x_min, x_max)")
        return auto_bead_columns(z, margin_cols)
    lo, hi = x_range_mm
    idx = np.flatnonzero((x_mm >= lo) & (x_mm <= hi))
    if idx.size == 0:
        raise ValueError(f"x range {x_range_mm} mm is outside the scan ({x_mm[0]:.2f}..{x_mm[-1]:.2f} mm)")
    return int(idx[0]), int(idx[-1]) + 1


def segment_figures(
    hm: HeightMap,
    segment_mm: float = 5.0,
    cutoff_mm: float = DEFAULT_CUTOFF_MM,
    x_range_mm=None,
    lmax: int = DEFAULT_LMAX,
    gamma: float = DEFAULT_GAMMA,
    grading: GradingTable | None = None,
    keep_maps: bool = False,
) -> list[SegmentFigures]:
    """Figures of consecutive ``segment_mm`` segments along y of a whole scan (same as the live analyser)."""
    an = SegmentAnalyzer(hm.x_mm, hm.dy_mm, segment_mm, cutoff_mm, x_range_mm, lmax, gamma, grading, keep_maps,
                         y0_mm=hm.y0_mm)
    out = an.add_rows(hm.z_mm)
    out += an.finish()
    return out


class SegmentAnalyzer:
    """Segment figures while the scan grows: ``add_rows`` returns the segments completed so far.

    Args:
        x_mm: (nx,) column positions of every row (a common grid), mm.
        dy_mm: row pitch along the weld, mm.
        x_range_mm: None (all columns), "auto" (bead crown, decided on the first segment), or (lo, hi).
    """

    def __init__(self, x_mm: np.ndarray, dy_mm: float, segment_mm: float = 5.0, cutoff_mm: float = DEFAULT_CUTOFF_MM,
                 x_range_mm=None, lmax: int = DEFAULT_LMAX, gamma: float = DEFAULT_GAMMA,
                 grading: GradingTable | None = None, keep_maps: bool = True, y0_mm: float = 0.0) -> None:
        self.x_mm = np.asarray(x_mm, np.float64)
        self.dx = float(np.median(np.diff(self.x_mm))) if self.x_mm.size > 1 else 1.0
        self.dy = float(dy_mm)
        self.seg_rows = max(int(round(segment_mm / self.dy)), 8)
        self.cutoff = cutoff_mm
        self.m = (len(gaussian_weights(cutoff_mm, self.dy, DEFAULT_TRUNCATE)) - 1) // 2
        self.mx = (len(gaussian_weights(cutoff_mm, self.dx, DEFAULT_TRUNCATE)) - 1) // 2
        self.x_range = x_range_mm
        self.cols: tuple[int, int] | None = None
        self.lmax, self.gamma, self.keep = lmax, gamma, keep_maps
        #: why the segments are not graded ("" when they are, or when no table was given)
        self.grading_note = grading.mismatch(self.dx, self.dy, cutoff_mm, lmax, "the scan") if grading is not None else ""
        self.grading = grading if not self.grading_note else None
        self.y0 = y0_mm
        self.rows: list[np.ndarray] = []
        self.next_index = 0
        self.results: list[SegmentFigures] = []

    @property
    def n_rows(self) -> int:
        return len(self.rows)

    def _segment(self, i: int, end_row: int) -> SegmentFigures | None:
        s0 = i * self.seg_rows
        s1 = min((i + 1) * self.seg_rows, end_row)
        b0 = max(s0 - self.m, 0)
        b1 = min(s1 + self.m, self.n_rows)
        block = np.vstack(self.rows[b0:b1])
        if self.cols is None and self.x_range is not None:
            self.cols = _resolve_cols(block, self.x_mm, self.x_range, self.mx)
        if block.shape[0] <= 2 * self.m:
            return None
        return _figures_for(block, self.dx, self.dy, (s0, s1), b0, self.cols, self.cutoff, self.lmax, self.gamma,
                            self.grading, i, self.y0, self.keep)

    def add_rows(self, z_rows: np.ndarray) -> list[SegmentFigures]:
        """Append rows (k, nx) or one row (nx,); return the figures of the segments now complete."""
        z_rows = np.atleast_2d(np.asarray(z_rows, np.float64))
        if z_rows.shape[1] != self.x_mm.size:
            raise ValueError(f"rows have {z_rows.shape[1]} points, the grid has {self.x_mm.size}")
        self.rows.extend(list(z_rows))
        done = []
        while (self.next_index + 1) * self.seg_rows + self.m <= self.n_rows:
            f = self._segment(self.next_index, (self.next_index + 1) * self.seg_rows)
            self.next_index += 1
            if f is not None:
                done.append(f)
        self.results.extend(done)
        return done

    def finish(self) -> list[SegmentFigures]:
        """Figures of the last, partial segment (its tail cropped by the datum), if long enough."""
        done = []
        if self.next_index * self.seg_rows < self.n_rows - self.m - 4:
            f = self._segment(self.next_index, self.n_rows)
            self.next_index += 1
            if f is not None:
                done.append(f)
        self.results.extend(done)
        return done
