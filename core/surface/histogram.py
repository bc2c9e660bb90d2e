"""Histogram texture descriptors of a grey-level image (paper 000 Fig. 12: third moment, entropy).

The descriptors of Gonzalez & Woods' statistical texture set, from the normalised histogram
p(z_i) of L = 256 grey levels z_i = 0..255:

- third moment mu_3 = sum (z_i - m)^3 p(z_i), reported normalised by (L - 1)^2 as in Gonzalez &
  Woods (so it stays in a readable range);
- entropy e = -sum p(z_i) log2 p(z_i), bits.

Heights become grey levels by ``to_grey``: by default a linear map of [min, max] of the map onto
0..255 (per-map normalisation, the usual way a depth map is shown as an image); ``mode="sigma"``
maps mean +- 3 Sq instead (clipped), which is robust to single spikes. The paper does not say
how it mapped depth to grey; this choice is stated in docs/surface.md.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LEVELS = 256


def to_grey(z: np.ndarray, mode: str = "minmax", k_sigma: float = 3.0) -> np.ndarray:
    """uint8 image of the heights (NaN -> the mean's grey level); see the module docstring."""
    v = z[np.isfinite(z)]
    if v.size == 0:
        return np.full(z.shape, 128, np.uint8)
    m = float(v.mean())
    if mode == "minmax":
        lo, hi = float(v.min()), float(v.max())
    elif mode == "sigma":
        s = float(v.std())
        lo, hi = m - k_sigma * s, m + k_sigma * s
    else:
        raise ValueError(f"mode must be 'minmax' or 'sigma', not {mode!r}")
    if hi <= lo:
        return np.full(z.shape, 128, np.uint8)
    g = (np.nan_to_num(z, nan=m) - lo) / (hi - lo) * (LEVELS - 1)
    return np.clip(np.rint(g), 0, LEVELS - 1).astype(np.uint8)


@dataclass(frozen=True)
class HistogramFeatures:
    third_moment: float
    entropy_bits: float


def histogram_features(grey: np.ndarray) -> HistogramFeatures:
    """Third moment (normalised by (L-1)^2) and entropy (bits) of a uint8 image."""
    h = np.bincount(np.asarray(grey, np.uint8).ravel(), minlength=LEVELS).astype(np.float64)
    p = h / h.sum()
    z = np.arange(LEVELS, dtype=np.float64)
    m = float((z * p).sum())
    mu3 = float((((z - m) ** 3) * p).sum()) / (LEVELS - 1) ** 2
    nz = p[p > 0]
    ent = float(-(nz * np.log2(nz)).sum())
    return HistogramFeatures(third_moment=mu3, entropy_bits=ent)
