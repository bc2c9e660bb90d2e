"""Roughness grades (smooth / rough / very rough) from thresholds calibrated on reference specimens.

A ``GradingTable`` holds, for an ordered list of grade labels, the thresholds between adjacent
grades on one primary feature (the segment DTC, F_crs, by default; Sa thresholds are kept beside
it for information). Calibration (``calibrate``) takes the segment values of reference specimens
of known grade; the threshold between grade i and i + 1 is the geometric mean of the largest value
of grade i and the smallest of grade i + 1 (the classes must not overlap, else CalibrationError).

The table also records the conditions its values depend on (spacing, cut-off, DTC Lmax and
gamma, segment length): DTC counts window sizes in pixels, so a table is valid only for maps of
the same spacing (``check_compatible``). File format: ``core.surface.grading_file``.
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
    spacing_mm: float = 0.05
    cutoff_mm: float = 0.8
    dtc_lmax: int = 5
    dtc_gamma: float = 2.5
    segment_mm: float = 5.0
    references: dict = field(default_factory=dict)   #: what the table was calibrated on
    created: str = ""
    version: int = 1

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

    def check_compatible(self, spacing_mm: float, cutoff_mm: float, lmax: int | None = None, source: str = "the map") -> None:
        """Raise CompatibilityError when the map's conditions differ from the calibration's."""
        if abs(spacing_mm - self.spacing_mm) > 0.02 * self.spacing_mm:
            raise CompatibilityError(
                f"{source} has a spacing of {spacing_mm:g} mm but the grading thresholds were calibrated at "
                f"{self.spacing_mm:g} mm; texture coarseness counts pixels, so the grade would be wrong. Resample the "
                f"map to {self.spacing_mm:g} mm or calibrate a grading file at this spacing.")
        if abs(cutoff_mm - self.cutoff_mm) > 1e-9:
            raise CompatibilityError(
                f"{source} was filtered with a {cutoff_mm:g} mm cut-off but the grading thresholds were calibrated "
                f"with {self.cutoff_mm:g} mm; use the same cut-off or recalibrate.")
        if lmax is not None and lmax != self.dtc_lmax:
            raise CompatibilityError(f"DTC Lmax {lmax} differs from the grading file's {self.dtc_lmax}; recalibrate.")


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
) -> GradingTable:
    """Thresholds from segment values of reference specimens, by grade label (DTC must separate them)."""
    labels = list(labels)
    prim = thresholds_between(dtc_values, labels, "dtc", strict=True)
    others = [thresholds_between(sa_um_values, labels, "Sa_um", strict=False)] if sa_um_values else []
    return GradingTable(labels=labels, primary=prim, others=others, spacing_mm=spacing_mm, cutoff_mm=cutoff_mm,
                        dtc_lmax=dtc_lmax, dtc_gamma=dtc_gamma, segment_mm=segment_mm,
                        references=references or {}, created=created)
