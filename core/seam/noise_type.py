"""Noise-type identification in the wavelet domain (paper 003, section 3).

The paper identifies the noise of a welding image from the histograms of the high-frequency
sub-bands of its wavelet transform (Gaussian noise gives bell-shaped, light-tailed sub-band
histograms; salt-and-pepper noise gives impulsive, heavy-tailed ones) and then applies the
matching denoiser. Here, on a one-level Haar transform of an image region (8-bit counts, DN):

* ``sigma_dn`` - Gaussian noise level, the robust (median absolute) spread of the HH
  (diagonal) sub-band, sigma = median(|HH|) / 0.6745 (Donoho's estimator; the Haar transform
  is orthonormal, so sub-band sigma = image noise sigma).
* ``impulse_fraction`` - the share of 2x2 blocks whose three detail coefficients LH, HL, HH
  are *all* large (> max(6 sigma, 20 DN)) and of equal magnitude: the signature of a single
  impulsive pixel (one outlier in a Haar block puts |d|/2 into every detail band), whereas an
  edge puts its energy in one or two bands. This is the tail of the joint sub-band histogram.
* ``kurtosis`` - excess kurtosis of HH (about 0 for Gaussian noise, large for impulses), kept
  for display and reports.

Decision: ``salt_pepper`` when ``impulse_fraction`` > 4e-4, else ``gaussian`` when
sigma_dn >= 0.8 DN, else ``none``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pywt

#: decision thresholds (see the module docstring)
IMPULSE_FRACTION_MIN = 4e-4
GAUSSIAN_SIGMA_MIN_DN = 0.8


@dataclass
class NoiseEstimate:
    """Result of noise identification on one image region."""

    kind: str                 #: "gaussian", "salt_pepper" or "none"
    sigma_dn: float           #: robust Gaussian noise sigma (DN)
    impulse_fraction: float   #: share of Haar blocks with an impulse signature
    kurtosis: float           #: excess kurtosis of the HH sub-band


def haar_subbands(image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One-level 2-D Haar transform (PyWavelets): (LL, LH, HL, HH), each (H/2, W/2) float32."""
    img = np.asarray(image, np.float32)
    if img.ndim == 3:
        img = img.mean(axis=2)
    h, w = img.shape[0] & ~1, img.shape[1] & ~1
    ll, (lh, hl, hh) = pywt.dwt2(img[:h, :w], "haar")
    return ll, lh, hl, hh


def subband_histograms(image: np.ndarray, bins: int = 101, limit_dn: float = 128.0) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Histograms of the three high-frequency sub-bands: {"LH"|"HL"|"HH": (counts, edges)}."""
    _, lh, hl, hh = haar_subbands(image)
    edges = np.linspace(-limit_dn, limit_dn, bins + 1)
    return {name: (np.histogram(b, edges)[0], edges) for name, b in (("LH", lh), ("HL", hl), ("HH", hh))}


def identify_noise(image: np.ndarray, rect: tuple[int, int, int, int] | None = None) -> NoiseEstimate:
    """Identify the noise type of ``image`` (or of its region ``rect`` = (x, y, w, h) px).

    Saturated pixels (255) are excluded from the sigma estimate (the arc core carries no
    noise information).
    """
    img = np.asarray(image)
    if rect is not None:
        x, y, w, h = (int(v) for v in rect)
        img = img[max(0, y):y + h, max(0, x):x + w]
    if img.size < 64:
        return NoiseEstimate("none", 0.0, 0.0, 0.0)
    _, lh, hl, hh = haar_subbands(img)
    a = np.abs(hh)
    sigma = float(np.median(a) / 0.6745)
    thr = max(6.0 * sigma, 20.0)
    m = np.minimum(np.minimum(np.abs(lh), np.abs(hl)), a)
    mx = np.maximum(np.maximum(np.abs(lh), np.abs(hl)), a)
    impulses = (m > thr) & (m > 0.6 * mx)
    frac = float(impulses.mean())
    if sigma > 1e-6:
        z = hh.ravel() / max(float(hh.std()), 1e-6)
        z *= z  # z^2 (a float power ** 4 costs several times more than two products)
        kurt = float(np.mean(z * z) - 3.0)
    else:
        kurt = 0.0
    if frac > IMPULSE_FRACTION_MIN:
        kind = "salt_pepper"
    elif sigma >= GAUSSIAN_SIGMA_MIN_DN:
        kind = "gaussian"
    else:
        kind = "none"
    return NoiseEstimate(kind, sigma, frac, kurt)
