"""Tamura coarseness (Tamura, Mori & Yamawaki 1978), for comparison with DTC (paper 000 Fig. 5, 10).

For k = 1..Lmax: A_k = mean over the 2^k x 2^k window at (x, y) (columns x - 2^(k-1) ..
x + 2^(k-1) - 1, same for rows); E_k,h = |A_k(x + 2^(k-1), y) - A_k(x - 2^(k-1), y)| compares the
two adjacent, non-overlapping windows left and right of the pixel, E_k,v the ones above and
below. S_best = 2^k of the k maximising max(E_k,h, E_k,v); F_crs = mean S_best (px). Borders are
mirrored. Like DTC it does not depend on the gain or offset of the heights.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.surface.dtc import _BoxMeans

DEFAULT_TAMURA_LMAX = 5


@dataclass
class TamuraResult:
    s_best: np.ndarray   #: (H, W) best window size per pixel, px (2 .. 2^Lmax)
    f_crs: float         #: mean S_best, px
    lmax: int


def tamura_coarseness(f: np.ndarray, lmax: int = DEFAULT_TAMURA_LMAX) -> TamuraResult:
    """Tamura coarseness map and value of ``f`` (NaN set to the mean and left out of F_crs)."""
    f = np.asarray(f, np.float64)
    if f.ndim != 2:
        raise ValueError(f"Tamura coarseness needs a 2-D image, got shape {f.shape}")
    ok = np.isfinite(f)
    if not ok.all():
        f = np.where(ok, f, f[ok].mean() if ok.any() else 0.0)
    box = _BoxMeans(f, pad=2 ** lmax + 2)
    best = np.full(f.shape, -1.0, np.float64)
    s_best = np.zeros(f.shape, np.int16)
    for k in range(1, lmax + 1):
        h = 2 ** (k - 1)
        w = 2 ** k
        # window of size w whose centre is at offset d: rows/cols d - h .. d + h - 1
        def a(dy: int, dx: int) -> np.ndarray:
            return box.mean(dy - h, dx - h, w, w)
        eh = np.abs(a(0, h) - a(0, -h))
        ev = np.abs(a(h, 0) - a(-h, 0))
        e = np.maximum(eh, ev)
        better = e > best
        best[better] = e[better]
        s_best[better] = w
    f_crs = float(s_best[ok].mean()) if ok.any() else float("nan")
    return TamuraResult(s_best=s_best, f_crs=f_crs, lmax=lmax)
