"""Dynamic texture coarseness (DTC), paper 000 section III-B, Eq. 6-12.

Written from the paper's text; there is no other reference implementation. Steps:

1. ``A_k(x, y)`` = mean of f over the 4k x 4k window i = x-2k .. x+2k-1, j = y-2k .. y+2k-1
   (Eq. 6), k = 1..Lmax; for k = 0 the 3 x 3 window centred on (x, y).
2. ``E_k,h = |A_k'(x + rho, y) - A_k(x, y)|``, ``E_k,v = |A_k'(x, y + rho) - A_k(x, y)|``
   (Eq. 7-8): the eccentric overlapping window pair, k' = max(k - L_b, 0), rho = 2k' + 1,
   L_b = Lmax - a with a = 3 for Lmax >= 5 and a = min(2, Lmax - 1) for Lmax < 5, L_b >= 1.
3. ``E_k = max(E_k,h, E_k,v)`` (Eq. 10); per pixel E_min = min_k E_k, and its mean over the
   image is the Ē_min of the thresholds tau_0 = Ē_min / 1.5 and t_m = 1.8 Ē_min.
   t_M = mean of the local non-zero maxima (3 x 3 neighbourhood) of E_0.
4. k_max per pixel (Eq. 9 rules):
   (i) E_0 > t_M -> k_max = 0 (texture boundary point);
   (ii) else, if DE_k = |E_k - E_k-1| < tau_0 for all Lmax - 1 differences k = 2..Lmax and
        E_k < t_m for all k = 1..Lmax -> k_max = Lmax (interior of a large primitive);
   (iii) else k_max = argmax_{k = 1..Lmax} E_k (interior of a smaller primitive).
   S_best = 4 k_max (px), F_crs = mean(S_best ** gamma) (Eq. 12), gamma = 2.5.

Interpretations the text leaves open, stated here: x is the column and y the row index; the
Lmax - 1 differences of rule (ii) are those between the 4k-windows (k = 2..Lmax); rule (iii)
searches k = 1..Lmax (k_max = 0 is reserved for boundary points, rule (i)); window means use
mirrored data at the image borders and an eccentric window past the last column/row takes the
last window's value (the paper "ignores the image boundary"); E_min is the minimum over
k = 0..Lmax.

All thresholds scale with f, so DTC does not depend on the gain or offset of the heights ->
grey mapping: it measures the lateral size of texture primitives in pixels, not their height.
The input can therefore be the roughness surface itself (any unit). NaN pixels are set to the
mean of the valid pixels and left out of F_crs.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

DEFAULT_LMAX = 5
DEFAULT_GAMMA = 2.5


def deviation_ratio(lmax: int) -> int:
    """L_b of Eq. 7-8: Lmax - a, a = 3 (Lmax >= 5) or min(2, Lmax - 1) (Lmax < 5), at least 1."""
    if lmax < 1:
        raise ValueError("Lmax must be at least 1")
    a = 3 if lmax >= 5 else min(2, lmax - 1)
    return max(lmax - a, 1)


def window_pair(k: int, lmax: int) -> tuple[int, int]:
    """(k', rho) of the eccentric window pair for scale k."""
    kp = max(k - deviation_ratio(lmax), 0)
    return kp, 2 * kp + 1


@dataclass
class DTCResult:
    s_best: np.ndarray      #: (H, W) optimal size per pixel, px (0, 4, ..., 4 Lmax)
    k_max: np.ndarray       #: (H, W) int8 chosen scale
    f_crs: float            #: Eq. 12, px ** gamma
    t_M: float
    e_min_mean: float       #: Ē_min
    tau_0: float
    t_m: float
    lmax: int
    gamma: float
    l_b: int

    def fraction(self, k: int) -> float:
        """Share of pixels with k_max == k."""
        return float(np.mean(self.k_max == k))


class _BoxMeans:
    """Window means of a mirrored image by one integral image (used by the Tamura coarseness)."""

    def __init__(self, f: np.ndarray, pad: int) -> None:
        self.ny, self.nx = f.shape
        self.pad = pad
        fp = cv2.copyMakeBorder(f, pad, pad, pad, pad, cv2.BORDER_REFLECT_101) if pad else f
        self.I = cv2.integral(fp, sdepth=cv2.CV_64F)

    def mean(self, r0: int, c0: int, h: int, w: int) -> np.ndarray:
        """Mean over the window of rows y+r0 .. y+r0+h-1, columns x+c0 .. x+c0+w-1, for every (y, x)."""
        p = self.pad
        t, l = r0 + p, c0 + p
        I, ny, nx = self.I, self.ny, self.nx
        s = I[t + h:t + h + ny, l + w:l + w + nx] - I[t:t + ny, l + w:l + w + nx] \
            - I[t + h:t + h + ny, l:l + nx] + I[t:t + ny, l:l + nx]
        return s * (1.0 / (h * w))


def local_nonzero_maxima_mean(e0: np.ndarray) -> float:
    """t_M: mean of the values of E_0 that are local maxima of their 3 x 3 neighbourhood and > 0."""
    e = np.ascontiguousarray(e0, np.float32)
    dil = cv2.dilate(e, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REFLECT)
    peaks = (e >= dil) & (e > 0)
    return float(e0[peaks].mean()) if np.any(peaks) else 0.0


def window_means(f: np.ndarray, k: int) -> np.ndarray:
    """A_k of Eq. 6 at every pixel: the 4k x 4k window x-2k .. x+2k-1 (3 x 3 centred for k = 0),
    mirrored data at the borders (OpenCV box filter, BORDER_REFLECT_101)."""
    if k == 0:
        return cv2.boxFilter(f, -1, (3, 3), borderType=cv2.BORDER_REFLECT_101)
    return cv2.boxFilter(f, -1, (4 * k, 4 * k), anchor=(2 * k, 2 * k), borderType=cv2.BORDER_REFLECT_101)


def energy_stack(f: np.ndarray, lmax: int = DEFAULT_LMAX) -> np.ndarray:
    """E_k (Eq. 7, 8, 10) for k = 0..Lmax, shape (Lmax + 1, H, W), float32.

    The eccentric window A_k'(x + rho) of a pixel within rho of the last column (row) takes the
    value of the last window (replicated): the paper ignores the image boundary.
    """
    f = np.ascontiguousarray(f, np.float64)
    ny, nx = f.shape
    means: dict[int, np.ndarray] = {}
    shifted: dict[tuple[int, int], np.ndarray] = {}
    out = np.empty((lmax + 1,) + f.shape, np.float32)
    for k in range(lmax + 1):
        kp, rho = window_pair(k, lmax)
        if k not in means:
            means[k] = window_means(f, k)
        if kp not in means:
            means[kp] = window_means(f, kp)
        if (kp, rho) not in shifted:
            shifted[(kp, rho)] = cv2.copyMakeBorder(means[kp], 0, rho, 0, rho, cv2.BORDER_REPLICATE)
        a, bp = means[k], shifted[(kp, rho)]
        eh = np.abs(bp[:ny, rho:rho + nx] - a)
        ev = np.abs(bp[rho:rho + ny, :nx] - a)
        np.maximum(eh, ev, out=eh)
        out[k] = eh
    return out


def dtc(f: np.ndarray, lmax: int = DEFAULT_LMAX, gamma: float = DEFAULT_GAMMA) -> DTCResult:
    """Dynamic texture coarseness of the image (or roughness surface) ``f``.

    Args:
        f: (H, W) intensities or heights; NaN allowed (see module docstring).
        lmax: maximum window scale Lmax (paper: usually 3-5).
        gamma: power of Eq. 12 (paper: 2.5).
    """
    f = np.asarray(f, np.float64)
    if f.ndim != 2:
        raise ValueError(f"DTC needs a 2-D image, got shape {f.shape}")
    if not 1 <= lmax <= 8:
        raise ValueError("Lmax must be 1..8 (the paper uses 3-5)")
    ok = np.isfinite(f)
    all_ok = bool(ok.all())
    if not all_ok:
        if not ok.any():
            raise ValueError("DTC: the image has no finite value")
        f = np.where(ok, f, f[ok].mean())
    e = energy_stack(f, lmax)
    e0 = e[0]
    t_M = local_nonzero_maxima_mean(e0)
    e_min_mean = float(e.min(axis=0).mean(dtype=np.float64))
    tau0 = e_min_mean / 1.5
    t_m = 1.8 * e_min_mean
    k_max = (np.argmax(e[1:], axis=0) + 1).astype(np.int8)   # rule (iii)
    if lmax >= 2:
        de_small = np.all(np.abs(np.diff(e[1:], axis=0)) < tau0, axis=0)
    else:
        de_small = np.ones(f.shape, bool)
    large = de_small & np.all(e[1:] < t_m, axis=0)
    k_max[large] = lmax                                       # rule (ii)
    k_max[e0 > t_M] = 0                                       # rule (i) has priority
    s_best = 4 * k_max.astype(np.int16)
    sg = s_best.astype(np.float64) ** gamma
    f_crs = float(sg.mean()) if all_ok else float(sg[ok].mean())
    return DTCResult(s_best=s_best, k_max=k_max, f_crs=f_crs, t_M=t_M, e_min_mean=e_min_mean,
                     tau_0=tau0, t_m=t_m, lmax=lmax, gamma=float(gamma), l_b=deviation_ratio(lmax))
