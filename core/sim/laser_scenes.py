"""Laser-line test scenes with exact ground truth.

- ``synthetic_stripe``: an analytic Gaussian stripe image (pixel-integrated across the line,
  supersampled along it) with a known centre per column, read + shot noise, speckle, gaps,
  saturation and a doubled reflection: the stripe detector's own test bed.
- scene ``light-plane``: the profile sensor of ``core.sim.profile_sensor`` looking at a
  chessboard at several poses, each as a laser-off / laser-on pair, with the exact light
  plane, board poses and stripe line in the truth.
- scene ``concave``: the paper-000 "standard concave workpiece": a plate with circular-arc
  grooves of widths 3, 5, 7, 9, 11, 13, 15 mm running along the travel, scanned groove by
  groove by the profile sensor (paper camera, laser at 45 deg).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import cv2
import numpy as np
from scipy.special import erf

# =========================================================================== synthetic stripes


@dataclass
class SyntheticStripe:
    image: np.ndarray           #: (H, W) uint8
    v_true: np.ndarray          #: (W,) true centre row per column, NaN where there is no stripe
    sigma_px: np.ndarray        #: (W,) true stripe sigma across the line (px)
    saturated: np.ndarray       #: (W,) bool, the stripe peak clips in this column
    reflection_v: np.ndarray    #: (W,) centre row of the reflection, NaN where none


def synthetic_stripe(
    width: int = 1280,
    height: int = 1024,
    rng: np.random.Generator | None = None,
    centre: Callable[[np.ndarray], np.ndarray] | None = None,
    sigma_px: float | Callable[[np.ndarray], np.ndarray] = 2.0,
    amplitude_dn: float = 160.0,
    background_dn: float = 12.0,
    read_noise_dn: float = 2.5,
    full_well_e: float = 10000.0,
    speckle: float = 0.2,
    speckle_grain_px: float = 1.0,
    gaps: Sequence[tuple[int, int]] = (),
    reflection: tuple[float, float, int, int] | None = None,
    background_texture_dn: float = 0.0,
    supersample_u: int = 4,
) -> SyntheticStripe:
    """Render an analytic laser stripe.

    The stripe is ``A exp(-d^2 / (2 sigma^2))`` in the perpendicular distance d from the centre
    curve ``v = centre(u)`` (default: a gentle wave around the middle row), integrated exactly
    over each pixel across the line (erf) and averaged over ``supersample_u`` samples along it.
    Speckle multiplies the laser light by ``1 + speckle * n`` with n a unit-variance random field
    of correlation ``speckle_grain_px``. Columns in ``gaps`` ([u0, u1) ranges) have no stripe.
    ``reflection = (offset_px, ratio, u0, u1)`` adds a second, dimmer stripe ``offset_px`` below
    the first in columns [u0, u1). Shot noise (``full_well_e`` electrons at 255 DN) and read
    noise are Gaussian; the result is rounded and clipped to 0..255 (saturation).
    """
    rng = rng or np.random.default_rng(0)
    if centre is None:
        v0 = 0.5 * (height - 1)
        centre = lambda u: v0 + 0.12 * height * np.sin(2 * np.pi * u / (1.3 * width)) + 0.02 * (u - width / 2)  # noqa: E731
    sig = sigma_px if callable(sigma_px) else (lambda u, s=float(sigma_px): np.full(np.shape(u), s))
    s = supersample_u
    us = (np.arange(width)[:, None] + (np.arange(s) + 0.5) / s - 0.5).ravel()  # (W*s,)
    c = centre(us)
    dc = np.gradient(c, us)
    sig_col = sig(us) * np.sqrt(1 + dc * dc)  # the perpendicular profile seen along a column
    # exact integral over the pixel rows [v - 0.5, v + 0.5] of A exp(-(y-c)^2/(2 s_col^2)) * (peak scale)
    # (peak amplitude A refers to the perpendicular profile; along the column the peak is the same)
    v = np.arange(height, dtype=np.float64)[:, None]
    k = np.sqrt(2.0) * sig_col[None, :]
    prof = 0.5 * np.sqrt(2 * np.pi) * sig_col[None, :] * (erf((v + 0.5 - c[None, :]) / k) - erf((v - 0.5 - c[None, :]) / k))
    lines = [prof]
    refl_v = np.full(width, np.nan)
    if reflection is not None:
        off, ratio, r0, r1 = reflection
        in_r = (us >= r0 - 0.5) & (us < r1 - 0.5)
        c2 = c + off
        prof2 = 0.5 * np.sqrt(2 * np.pi) * sig_col[None, :] * (erf((v + 0.5 - c2[None, :]) / k) - erf((v - 0.5 - c2[None, :]) / k))
        lines.append(ratio * prof2 * in_r[None, :])
        refl_v[r0:r1] = centre(np.arange(r0, r1, dtype=float)) + off
    laser = sum(lines) * amplitude_dn  # (H, W*s)
    laser = laser.reshape(height, width, s).mean(axis=2)
    present = np.ones(width, bool)
    for g0, g1 in gaps:
        present[g0:g1] = False
    laser[:, ~present] = 0.0
    if speckle > 0:
        n = rng.standard_normal((height, width)).astype(np.float32)
        if speckle_grain_px > 0:
            n = cv2.GaussianBlur(n, (0, 0), speckle_grain_px / 3.33)  # correlation FWHM = grain
            n /= max(float(n.std()), 1e-9)
        laser = laser * np.clip(1 + speckle * n, 0, None)
    bg = np.full((height, width), background_dn, np.float32)
    if background_texture_dn > 0:
        t = cv2.GaussianBlur(rng.standard_normal((height, width)).astype(np.float32), (0, 0), 6.0)
        bg = bg + background_texture_dn * t / max(float(t.std()), 1e-9)
    img = bg + laser
    if full_well_e > 0:
        e = np.clip(img, 0, None) / 255.0 * full_well_e
        img = (e + rng.standard_normal(img.shape).astype(np.float32) * np.sqrt(e)) / full_well_e * 255.0
    img = img + rng.standard_normal(img.shape).astype(np.float32) * read_noise_dn
    peak_clean = (bg + amplitude_dn * (1 + 2 * speckle)).max(axis=0)
    out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    uc = np.arange(width, dtype=np.float64)
    v_true = centre(uc)
    v_true = np.where(present & (v_true >= 0) & (v_true <= height - 1), v_true, np.nan)
    sat = present & (peak_clean >= 255)
    return SyntheticStripe(out, v_true, sig(uc), sat, refl_v)
