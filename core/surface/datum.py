"""2-D Gaussian datum (reference) surface and the roughness surface (paper 000, Eq. 4-5).

The datum is the height map filtered with the areal Gaussian weighting function

    g(k, l) = 1 / (alpha^2 lambda_xc lambda_yc) * exp(-pi ((k dx / (alpha lambda_xc))^2
                                                           + (l dy / (alpha lambda_yc))^2))

with alpha = sqrt(ln 2 / pi) = 0.4697, so that a sine of wavelength lambda_c keeps 50 % of its
amplitude in the datum (and 50 % in the roughness surface, which is ``z - datum``). The
weighting function is separable, so the filter runs as two 1-D convolutions.

Discretisation (stated, because Eq. 4 leaves it open):

- The sum of Eq. 4 runs over k = -M..M, l = -N..N with M = ceil(truncate * lambda_xc / dx)
  (``truncate`` = 0.75 by default, i.e. +-4 Gaussian sigmas; the weight at the end of the kernel
  is exp(-8) = 3e-4 of the centre). The discrete weights are normalised to sum to 1 (Eq. 4's
  ``g dx dy`` sums to 1 only in the continuous limit), so a plane is reproduced exactly.

Edge handling (``edge``):

- ``"crop"`` (default, Eq. 4 literally): the datum exists only at i = M..LX-1-M,
  j = N..LY-1-N, where the whole kernel lies inside the data. The datum and roughness maps
  returned are that inner region; ``margin_px`` says how much was cut at each border
  (0.75 lambda_c, i.e. 0.6 mm for the 0.8 mm cut-off).
- ``"reflect"``: the data are mirrored at the border (half-sample symmetric, like
  ``scipy.ndimage`` / surfalize's default) and the maps keep their full size. Border values
  are then biased by the mirror; use it only for maps too small to crop.

Missing points (NaN): ``nan_policy="raise"`` (default) refuses the map with a message;
``"ignore"`` uses normalised convolution (the weights of missing points are left out and the
rest renormalised), and the roughness map keeps NaN where the input had NaN.

Units: heights and spacings in mm; pixel counts are named ``_px``. Rows are y, columns x.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from core.errors import InputError
from core.surface.heightmap import HeightMap

#: ISO 16610-21 / paper 000 Eq. 3: alpha = sqrt(ln 2 / pi).
ALPHA = math.sqrt(math.log(2.0) / math.pi)
DEFAULT_CUTOFF_MM = 0.8
DEFAULT_TRUNCATE = 0.75
#: At least this many samples per cut-off wavelength, else the spacing is refused as implausible.
MIN_SAMPLES_PER_CUTOFF = 5


def gaussian_sigma_mm(cutoff_mm: float) -> float:
    """Standard deviation (mm) of the ISO Gaussian with cut-off ``cutoff_mm``: alpha lambda_c / sqrt(2 pi)."""
    return ALPHA * cutoff_mm / math.sqrt(2.0 * math.pi)


def gaussian_weights(cutoff_mm: float, step_mm: float, truncate: float = DEFAULT_TRUNCATE) -> np.ndarray:
    """Normalised 1-D weights of Eq. 5 along one axis: samples k = -M..M, M = ceil(truncate lambda_c / step)."""
    m = int(math.ceil(truncate * cutoff_mm / step_mm - 1e-9))
    t = np.arange(-m, m + 1, dtype=np.float64) * step_mm
    w = np.exp(-math.pi * (t / (ALPHA * cutoff_mm)) ** 2)
    return w / w.sum()


def transmission(cutoff_mm: float, step_mm: float, wavelength_mm: float, truncate: float = DEFAULT_TRUNCATE) -> float:
    """Amplitude transmission of the discrete datum filter for a sine of ``wavelength_mm`` (0.5 at the cut-off)."""
    w = gaussian_weights(cutoff_mm, step_mm, truncate)
    m = (len(w) - 1) // 2
    t = np.arange(-m, m + 1) * step_mm
    return float(np.sum(w * np.cos(2 * math.pi * t / wavelength_mm)))


@dataclass
class DatumResult:
    """Datum and roughness surfaces (mm) on the evaluation area.

    ``datum.z_mm + roughness.z_mm`` equals the input heights on the evaluation area.
    ``margin_px`` = (rows cut at top/bottom, columns cut at left/right); (0, 0) for "reflect".
    """

    datum: HeightMap
    roughness: HeightMap
    margin_px: tuple[int, int]
    cutoff_x_mm: float
    cutoff_y_mm: float
    edge: str


def check_spacing(hm: HeightMap, cutoff_x_mm: float, cutoff_y_mm: float, source: str = "the height map") -> None:
    """Refuse spacings that cannot be right for the cut-off, with a message naming the fix."""
    for name, step, cut in (("x", hm.dx_mm, cutoff_x_mm), ("y", hm.dy_mm, cutoff_y_mm)):
        if not (math.isfinite(step) and step > 0):
            raise InputError(f"{source}: the {name} spacing is {step!r} mm; it must be a positive number of mm "
                             f"(give it with --spacing-mm, e.g. 0.02 for 20 um).")
        if not (math.isfinite(cut) and cut > 0):
            raise InputError(f"{source}: the {name} cut-off is {cut!r} mm; it must be a positive number of mm (default 0.8).")
        if cut / step < MIN_SAMPLES_PER_CUTOFF:
            raise InputError(
                f"{source}: the {name} spacing of {step:g} mm gives only {cut / step:.1f} samples per {cut:g} mm cut-off "
                f"(at least {MIN_SAMPLES_PER_CUTOFF} are needed). Is the spacing in mm? (20 um is 0.02 mm.) "
                f"Otherwise use a longer cut-off.")


def _convolve(z: np.ndarray, wx: np.ndarray, wy: np.ndarray, edge: str) -> np.ndarray:
    border = cv2.BORDER_REFLECT if edge == "reflect" else cv2.BORDER_REPLICATE
    return cv2.sepFilter2D(np.ascontiguousarray(z, np.float64), cv2.CV_64F, wx, wy, borderType=border)


def gaussian_datum(
    hm: HeightMap,
    cutoff_mm: float = DEFAULT_CUTOFF_MM,
    cutoff_y_mm: float | None = None,
    edge: str = "crop",
    truncate: float = DEFAULT_TRUNCATE,
    nan_policy: str = "raise",
    source: str = "the height map",
) -> DatumResult:
    """Gaussian datum of ``hm`` (Eq. 4-5) and the roughness surface z - datum.

    Args:
        hm: heights in mm, rows along y.
        cutoff_mm: lambda_xc (and lambda_yc unless ``cutoff_y_mm`` is given), mm.
        edge: "crop" (Eq. 4, default) or "reflect"; see the module docstring.
        truncate: kernel half-width in cut-off wavelengths.
        nan_policy: "raise" or "ignore" (normalised convolution).
        source: how to name the map in error messages (e.g. the file name).
    """
    cy = cutoff_mm if cutoff_y_mm is None else cutoff_y_mm
    check_spacing(hm, cutoff_mm, cy, source)
    if edge not in ("crop", "reflect"):
        raise ValueError(f"edge must be 'crop' or 'reflect', not {edge!r}")
    z = hm.z_mm
    wx = gaussian_weights(cutoff_mm, hm.dx_mm, truncate)
    wy = gaussian_weights(cy, hm.dy_mm, truncate)
    mx, my = (len(wx) - 1) // 2, (len(wy) - 1) // 2
    ny, nx = z.shape
    if edge == "crop" and (nx <= 2 * mx or ny <= 2 * my):
        raise InputError(
            f"{source} is {nx * hm.dx_mm:.3g} x {ny * hm.dy_mm:.3g} mm ({nx} x {ny} points); the {cutoff_mm:g} mm cut-off "
            f"crops {mx * hm.dx_mm:.3g} mm at each border, which leaves nothing to evaluate. Scan a larger area, "
            f"check the spacing, or use a shorter cut-off.")
    valid = np.isfinite(z)
    n_bad = int(z.size - np.count_nonzero(valid))
    if n_bad:
        if nan_policy == "raise":
            raise InputError(
                f"{source} has {n_bad} missing points (NaN, {100.0 * n_bad / z.size:.1f} % of the map). Roughness needs a "
                f"complete map: repair the lost stripe data (weldscope repair), fill or crop the gaps, then retry.")
        if nan_policy != "ignore":
            raise ValueError(f"nan_policy must be 'raise' or 'ignore', not {nan_policy!r}")
        if n_bad == z.size:
            raise InputError(f"{source} has no measured point at all.")
        zf = np.where(valid, z, 0.0)
        num = _convolve(zf, wx, wy, edge)
        den = _convolve(valid.astype(np.float64), wx, wy, edge)
        with np.errstate(invalid="ignore", divide="ignore"):
            datum = np.where(den > 1e-6, num / np.maximum(den, 1e-300), np.nan)
    else:
        datum = _convolve(z, wx, wy, edge)
    if edge == "crop":
        sl = (slice(my, ny - my), slice(mx, nx - mx))
        margin = (my, mx)
    else:
        sl = (slice(None), slice(None))
        margin = (0, 0)
    d = datum[sl]
    r = z[sl] - d
    x0 = hm.x0_mm + margin[1] * hm.dx_mm
    y0 = hm.y0_mm + margin[0] * hm.dy_mm
    meta = dict(hm.meta)
    return DatumResult(
        datum=HeightMap(d, hm.dx_mm, hm.dy_mm, x0, y0, meta),
        roughness=HeightMap(r, hm.dx_mm, hm.dy_mm, x0, y0, meta),
        margin_px=margin,
        cutoff_x_mm=float(cutoff_mm),
        cutoff_y_mm=float(cy),
        edge=edge,
    )
