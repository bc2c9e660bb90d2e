"""Roughness grades (smooth / rough / very rough) from thresholds calibrated on reference specimens.

A ``GradingTable`` holds, for an ordered list of grade labels, the thresholds between adjacent
grades on one primary feature (the segment DTC, F_crs, by default; Sa thresholds are kept beside
it for information). Calibration (``calibrate``) takes the segment values of reference specimens
of known grade; the threshold between grade i and i + 1 is the geometric mean of the largest value
of grade i and the smallest of grade i + 1 (the classes must not overlap, else CalibrationError).

The table also records the conditions its values depend on (the sampling grid, cut-off, DTC Lmax
and gamma, segment length): DTC counts window sizes in pixels, so a table is valid only for maps
sampled on the same grid (``check_compatible``, ``mismatch``). The grid is ``spacing_mm`` across
the weld (x, columns) by ``spacing_y_mm`` along it (y, rows; the profile pitch of a scan);
``spacing_y_mm`` equals ``spacing_mm`` for a square grid. Several tables (one per grid) can be
shipped; ``select_table`` picks the one whose conditions match a map, ``table_for_profiles`` the
one a live pass can use given its profile pitch and the sensor's own column spacing (downsampling
only), and both say plainly why nothing matches. File format: ``core.surface.grading_file``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from core.errors import CalibrationError, CompatibilityError

DEFAULT_LABELS = ("smooth", "rough", "very rough")


@dataclass
class FeatureThresholds:
    feature: str                     #: "dtc" or "Sa_um"
    thresholds: list[float | None]   #: len(labels) - 1; None where the references overlap
    ranges: dict[str, list[float]]   #: label -> [min, max] of the reference values


@dataclass
class GradingTable:
    labels: list[str]
    primary: FeatureThresholds
    others: list[FeatureThresholds] = field(default_factory=list)
    spacing_mm: float = 0.05         #: x spacing (across the weld, columns), mm
    cutoff_mm: float = 0.8
    dtc_lmax: int = 5
    dtc_gamma: float = 2.5
    segment_mm: float = 5.0
    references: dict = field(default_factory=dict)   #: what the table was calibrated on
    created: str = ""
    version: int = 1
    spacing_y_mm: float | None = None   #: y spacing (along the weld, rows), mm; None = spacing_mm (square)
    source: str = ""                    #: where the table was read from (not stored in the file)

    def __post_init__(self) -> None:
        if self.spacing_y_mm is None:
            self.spacing_y_mm = self.spacing_mm

    @property
    def square(self) -> bool:
        return _same(self.spacing_mm, self.spacing_y_mm)

    def grid_text(self) -> str:
        """"0.05 mm" for a square grid, else "0.05 mm (x) x 0.12 mm (y)"."""
        if self.square:
            return f"{self.spacing_mm:g} mm"
        return f"{self.spacing_mm:g} mm (x, across) x {self.spacing_y_mm:g} mm (y, along the weld)"

    def mismatch(self, dx_mm: float, dy_mm: float, cutoff_mm: float, lmax: int | None = None,
                 source: str = "the map") -> str:
        """Why a map with spacings ``dx_mm`` (x) and ``dy_mm`` (y) cannot be graded by this table ("" if it can)."""
        if not (_same(dx_mm, self.spacing_mm) and _same(dy_mm, self.spacing_y_mm)):
            here = f"{dx_mm:g} mm" if _same(dx_mm, dy_mm) else f"{dx_mm:g} mm (x) x {dy_mm:g} mm (y)"
            return (f"{source} is sampled at {here} but the grading thresholds were calibrated at {self.grid_text()}; "
                    f"texture coarseness counts pixels, so the grade would be wrong. Resample the map to "
                    f"{self.grid_text()} or calibrate a grading file at this spacing.")
        if abs(cutoff_mm - self.cutoff_mm) > 1e-9:
            return (f"{source} was filtered with a {cutoff_mm:g} mm cut-off but the grading thresholds were calibrated "
                    f"with {self.cutoff_mm:g} mm; use the same cut-off or recalibrate.")
        if lmax is not None and lmax != self.dtc_lmax:
            return f"DTC Lmax {lmax} differs from the grading file's {self.dtc_lmax}; recalibrate."
        return ""

    def grade(self, value: float) -> str | None:
        """Label for a primary-feature value (None for NaN)."""
        if value is None or not math.isfinite(value):
            return None
        for label, thr in zip(self.labels, self.primary.thresholds):
            if thr is not None and value < thr:
                return label
        return self.labels[-1]

    def grade_index(self, value: float) -> int:
        g = self.grade(value)
        return -1 if g is None else self.labels.index(g)

    def check_compatible(self, spacing_mm: float, cutoff_mm: float, lmax: int | None = None, source: str = "the map",
                         spacing_y_mm: float | None = None) -> None:
        """Raise CompatibilityError when the map's conditions differ from the calibration's.

        ``spacing_mm`` is the map's x spacing; ``spacing_y_mm`` its y spacing (None: a square grid)."""
        why = self.mismatch(spacing_mm, spacing_mm if spacing_y_mm is None else spacing_y_mm, cutoff_mm, lmax, source)
        if why:
            raise CompatibilityError(why)


def _same(a: float, b: float, rel: float = 0.02) -> bool:
    """Two spacings agree within 2 % (encoder and float storage jitter)."""
    return abs(a - b) <= rel * max(abs(b), 1e-12)


def available_text(tables: list[GradingTable]) -> str:
    return ", ".join(t.grid_text() for t in tables) if tables else "none"


def select_table(tables: list[GradingTable], dx_mm: float, dy_mm: float, cutoff_mm: float = 0.8,
                 lmax: int | None = None, source: str = "the map") -> GradingTable:
    """The table calibrated for a map sampled at ``dx_mm`` x ``dy_mm`` with ``cutoff_mm``.

    Raises CompatibilityError naming the map's grid, the grids that have tables and what to do."""
    for t in tables:
        if not t.mismatch(dx_mm, dy_mm, cutoff_mm, lmax, source):
            return t
    here = f"{dx_mm:g} mm" if _same(dx_mm, dy_mm) else f"{dx_mm:g} mm (x) x {dy_mm:g} mm (y)"
    raise CompatibilityError(
        f"{source} is sampled at {here} with a {cutoff_mm:g} mm cut-off, and no grading table was calibrated for "
        f"that (tables exist for: {available_text(tables)}, cut-off "
        f"{', '.join(sorted({f'{t.cutoff_mm:g} mm' for t in tables})) or '-'}). Texture coarseness counts pixels, so "
        f"another table's grade would be wrong. Scan or resample at one of those spacings, or calibrate a table for "
        f"this one (python -m bench roughness --write-grading resources/grading_<dx>x<dy>mm.json --spacing-mm "
        f"{dx_mm:g} --spacing-y-mm {dy_mm:g}) on comparison specimens of known grade.")


def table_for_profiles(tables: list[GradingTable], pitch_mm: float, native_dx_mm: float, cutoff_mm: float = 0.8,
                       lmax: int | None = None) -> tuple[GradingTable | None, str]:
    """The table a live pass can be graded with, and "" - or None and a plain reason.

    A pass's rows are ``pitch_mm`` apart along the weld (travel per profile); across the weld the
    sensor measures every ``native_dx_mm``. A table fits when its y spacing is the pitch and its x
    spacing is at least the sensor's (the profiles are then resampled down to it: never upsampled,
    which would invent texture). Of several, the finest x spacing is taken."""
    fit = [t for t in tables if _same(pitch_mm, t.spacing_y_mm) and abs(cutoff_mm - t.cutoff_mm) <= 1e-9
           and (lmax is None or lmax == t.dtc_lmax) and t.spacing_mm >= native_dx_mm * (1 - 0.02)]
    if fit:
        return min(fit, key=lambda t: t.spacing_mm), ""
    near = [t for t in tables if _same(pitch_mm, t.spacing_y_mm)]
    if near:
        finest = min(t.spacing_mm for t in near)
        why = (f"the profiles are {pitch_mm:.3g} mm apart along the weld, but the sensor measures only every "
               f"{native_dx_mm:.3g} mm across it, coarser than the {finest:g} mm the grading table for this pitch "
               f"needs (resampling up would invent texture).")
    else:
        why = (f"the profiles are {pitch_mm:.3g} mm apart along the weld and no grading table was calibrated for "
               f"that pitch (tables exist for: {available_text(tables)}). Texture coarseness counts pixels, so another "
               f"table's grade would be wrong.")
    pitches = sorted({round(t.spacing_y_mm, 6) for t in tables})
    todo = (" Change the travel speed or the frame rate so that the pitch (speed / frame rate) is one of "
            f"{', '.join(f'{p:g}' for p in pitches)} mm, or calibrate a table for {pitch_mm:.3g} mm "
            "(docs/surface.md, 'Grading at other spacings').") if pitches else " Calibrate a grading table (docs/surface.md)."
    return None, "Not graded: " + why + todo


def thresholds_between(samples: dict[str, list[float]], labels: list[str], feature: str, strict: bool) -> FeatureThresholds:
    ranges = {}
    for lab in labels:
        v = np.asarray(samples.get(lab, []), float)
        v = v[np.isfinite(v)]
        if v.size == 0:
            raise CalibrationError(f"no reference values for grade '{lab}' ({feature}); scan at least one specimen of it.")
        ranges[lab] = [float(v.min()), float(v.max())]
    thr: list[float | None] = []
    for lo, hi in zip(labels[:-1], labels[1:]):
        a, b = ranges[lo][1], ranges[hi][0]
        if b <= a:
            if strict:
                raise CalibrationError(
                    f"the reference {feature} values of '{lo}' (up to {a:.4g}) and '{hi}' (from {b:.4g}) overlap, so no "
                    f"threshold separates them. Check the specimens' labels or use longer segments.")
            thr.append(None)
        else:
            thr.append(float(math.sqrt(a * b)) if a > 0 else 0.5 * (a + b))
    return FeatureThresholds(feature=feature, thresholds=thr, ranges=ranges)


def calibrate(
    dtc_values: dict[str, list[float]],
    sa_um_values: dict[str, list[float]] | None = None,
    labels: list[str] | tuple[str, ...] = DEFAULT_LABELS,
    spacing_mm: float = 0.05,
    cutoff_mm: float = 0.8,
    dtc_lmax: int = 5,
    dtc_gamma: float = 2.5,
    segment_mm: float = 5.0,
    references: dict | None = None,
    created: str = "",
    spacing_y_mm: float | None = None,
) -> GradingTable:
    """Thresholds from segment values of reference specimens, by grade label (DTC must separate them)."""
    labels = list(labels)
    prim = thresholds_between(dtc_values, labels, "dtc", strict=True)
    others = [thresholds_between(sa_um_values, labels, "Sa_um", strict=False)] if sa_um_values else []
    return GradingTable(labels=labels, primary=prim, others=others, spacing_mm=spacing_mm, cutoff_mm=cutoff_mm,
                        dtc_lmax=dtc_lmax, dtc_gamma=dtc_gamma, segment_mm=segment_mm,
                        references=references or {}, created=created, spacing_y_mm=spacing_y_mm)
