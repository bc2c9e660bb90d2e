"""The 70-d SURF-BRISK-KAZE descriptor of paper 002 (section 5.4, Eq. 14-18).

``V = (i_1 .. i_64, mu_r/255, mu_g/255, mu_b/255, delta_r/255, delta_g/255, delta_b/255)``:

* ``i_1 .. i_64``: the SURF descriptor (Bay et al., the paper's reference [19]) of every
  keypoint, whichever detector found it. Upright (U-SURF): the two cameras of a pool rig have
  the same roll, so orientation assignment would only add noise. For a keypoint of scale sigma
  the 20 sigma x 20 sigma window is split into 4 x 4 sub-regions; in each, the sums of the Haar
  responses dx, dy (filter side 2 sigma) and of |dx|, |dy| give 4 values; each sub-region is
  weighted by a Gaussian (sigma_w = 3.3 sigma) at its centre; the 64 values are normalised to
  unit length. Vectorised: sigma is quantised to a few levels (ratio ``level_ratio``); per level
  the Haar response images are built once with box filters (running sums, the equivalent of
  SURF's integral-image lookups) over the bounding box of that level's windows, and the
  sub-region sums are box sums of dx, dy, |dx|, |dy| (every pixel of a sub-region contributes,
  a dense version of SURF's 5 x 5 samples).
* the 6-d colour vector of Eq. 14-17: the mean and the variance of r, g, b over the keypoint's
  pixel and its 8 neighbours (n_c = 9) of the ORIGINAL colour image. Eq. 16 divides both by
  255; the variance is a squared quantity, so ``colour_mode="paper"`` (variance / 255, Eq. 16
  as printed) can dominate the unit-length SURF part, while ``colour_mode="std"`` uses the
  standard deviation / 255 (same units as the mean). ``colour_weight`` scales the 6 values.
"""
from __future__ import annotations

import cv2
import numpy as np

#: Smallest SURF scale (the 9 x 9 filter).
SIGMA_MIN = 1.2


def _box_sums(img: np.ndarray, rows: int, cols: int, pad: int) -> np.ndarray:
    """S[r, c] = sum of img over rows r-pad .. r-pad+rows-1, cols c-pad .. c-pad+cols-1 (the image
    zero-padded by ``pad``): cv2.boxFilter with the anchor at the box's top-left corner."""
    p = cv2.copyMakeBorder(img, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=0)
    return cv2.boxFilter(p, cv2.CV_32F, (cols, rows), anchor=(0, 0), normalize=False,
                         borderType=cv2.BORDER_CONSTANT)


def haar_images(grey01: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Haar wavelet responses dx, dy (H, W) float32 of filter side ``size`` (even, px).

    dx = sum(right half) - sum(left half), dy = sum(bottom half) - sum(top half) of the
    size x size square centred on the pixel (image zero outside).
    """
    h, w = grey01.shape
    k = max(size // 2, 1)
    # sums of k-wide x 2k-tall boxes (for dx) and 2k-wide x k-tall boxes (for dy)
    Bx = _box_sums(grey01, 2 * k, k, k)
    By = _box_sums(grey01, k, 2 * k, k)
    # padded index of image pixel r is r + k; the right half starts at column c, the left at c - k
    dx = Bx[0:h, k:k + w] - Bx[0:h, 0:w]
    dy = By[k:k + h, 0:w] - By[0:h, 0:w]
    return dx, dy


def scale_levels(sigma: np.ndarray, level_ratio: float = 1.3) -> tuple[np.ndarray, np.ndarray]:
    """Quantise scales: (level index per keypoint, level sigmas), geometric from SIGMA_MIN."""
    s = np.maximum(np.asarray(sigma, float), SIGMA_MIN)
    idx = np.rint(np.log(s / SIGMA_MIN) / np.log(level_ratio)).astype(int)
    n = int(idx.max()) + 1 if len(idx) else 0
    return idx, SIGMA_MIN * level_ratio ** np.arange(n)


def surf64(
    grey: np.ndarray,
    uv_px: np.ndarray,
    sigma_px: np.ndarray,
    level_ratio: float = 2.0,
    weight_sigma: float = 3.3,
) -> tuple[np.ndarray, np.ndarray]:
    """Upright SURF 64-d descriptors at keypoints ``uv_px`` (N, 2) of scale ``sigma_px`` (N,).

    ``weight_sigma``: sigma of the Gaussian window in units of the keypoint scale (SURF: 3.3).
    Returns (descriptors (N, 64) float32, valid (N,) bool); a keypoint is invalid when its
    20 sigma window leaves the image (its row is zero).
    """
    g = np.asarray(grey)
    h, w = g.shape[:2]
    uv = np.asarray(uv_px, float).reshape(-1, 2)
    n = len(uv)
    out = np.zeros((n, 64), np.float32)
    valid = np.zeros(n, bool)
    if n == 0:
        return out, valid
    scale = 255.0 if g.dtype == np.uint8 else (65535.0 if g.dtype == np.uint16 else 1.0)
    g01 = g.astype(np.float32) * np.float32(1.0 / scale)
    lvl, sig = scale_levels(sigma_px, level_ratio)
    # Sub-region grid: 4 x 4 squares of 5 sigma, centres at (-7.5, -2.5, 2.5, 7.5) sigma.
    cen = np.array([-7.5, -2.5, 2.5, 7.5])
    cy, cx = np.meshgrid(cen, cen, indexing="ij")
    cx, cy = cx.ravel(), cy.ravel()                     # (16,) in sigma units, row-major (y, x)
    wgt = np.exp(-(cx**2 + cy**2) / (2 * weight_sigma**2)).astype(np.float32)
    for L in np.unique(lvl):
        sel = np.flatnonzero(lvl == L)
        s = float(sig[L])
        haar = max(2, int(2 * round(s)))
        half = 10.0 * s + haar / 2.0
        u, v = uv[sel, 0], uv[sel, 1]
        ok = (u - half >= 0) & (u + half <= w - 1) & (v - half >= 0) & (v + half <= h - 1)
        sel, u, v = sel[ok], u[ok], v[ok]
        if len(sel) == 0:
            continue
        # work on the bounding box of this level's windows only
        bx0 = max(0, int(np.floor(u.min() - half)) - 1)
        by0 = max(0, int(np.floor(v.min() - half)) - 1)
        bx1 = min(w, int(np.ceil(u.max() + half)) + 2)
        by1 = min(h, int(np.ceil(v.max() + half)) + 2)
        dx, dy = haar_images(np.ascontiguousarray(g01[by0:by1, bx0:bx1]), haar)
        side = max(1, int(round(5.0 * s)))
        # top-left corner of each sub-region (pixel centres inside the 5 sigma square)
        x0 = np.rint(u[:, None] + (cx[None, :] - 2.5) * s).astype(int) - bx0
        y0 = np.rint(v[:, None] + (cy[None, :] - 2.5) * s).astype(int) - by0
        parts = []
        for R in (dx, dy, np.abs(dx), np.abs(dy)):
            S = _box_sums(R, side, side, 0)               # S[r, c] = sum over the side x side box at (r, c)
            hh, ww = S.shape
            parts.append(S[np.clip(y0, 0, hh - 1), np.clip(x0, 0, ww - 1)] * wgt[None, :])
        d = np.stack(parts, axis=-1).reshape(len(sel), 64)          # per sub-region: dx, dy, |dx|, |dy|
        norm = np.linalg.norm(d, axis=1, keepdims=True)
        good = norm[:, 0] > 1e-6
        d[good] /= norm[good]
        out[sel] = d
        valid[sel] = good
    return out, valid


def colour6(colour_bgr: np.ndarray, uv_px: np.ndarray, mode: str = "std") -> np.ndarray:
    """The 6-d colour vector of Eq. 14-17 at keypoints ``uv_px`` (N, 2).

    (mu_r, mu_g, mu_b) / 255 and (delta_r, delta_g, delta_b) / 255 over the keypoint's pixel and
    its 8 neighbours (n_c = 9, population variance as in Eq. 15; edge pixels are clamped).
    ``mode="paper"``: delta = variance (Eq. 16 as printed); ``mode="std"``: standard deviation.
    """
    img = np.asarray(colour_bgr)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    h, w = img.shape[:2]
    uv = np.asarray(uv_px, float).reshape(-1, 2)
    iu = np.clip(np.rint(uv[:, 0]).astype(int), 0, w - 1)
    iv = np.clip(np.rint(uv[:, 1]).astype(int), 0, h - 1)
    off = np.array([-1, 0, 1])
    uu = np.clip(iu[:, None, None] + off[None, None, :], 0, w - 1)
    vv = np.clip(iv[:, None, None] + off[None, :, None], 0, h - 1)
    nb = img[vv, uu, :3].reshape(len(uv), 9, 3).astype(np.float32)     # (N, 9, BGR)
    if img.dtype == np.uint16:
        nb *= 255.0 / 65535.0
    mu = nb.mean(axis=1)[:, ::-1]                                        # (r, g, b)
    var = nb.var(axis=1)[:, ::-1]
    if mode == "std":
        var = np.sqrt(var)
    elif mode != "paper":
        raise ValueError(f"colour mode must be 'paper' or 'std', got {mode!r}")
    return np.column_stack([mu / 255.0, var / 255.0]).astype(np.float32)


def descriptor70(
    grey: np.ndarray,
    colour_bgr: np.ndarray,
    uv_px: np.ndarray,
    sigma_px: np.ndarray,
    colour_mode: str = "std",
    colour_weight: float = 1.0,
    level_ratio: float = 2.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The 70-d descriptor V of Eq. 18: (N, 70) float32 and the valid mask (N,)."""
    d64, ok = surf64(grey, uv_px, sigma_px, level_ratio)
    if colour_weight == 0:
        return np.hstack([d64, np.zeros((len(d64), 6), np.float32)]), ok
    c6 = colour6(colour_bgr, uv_px, colour_mode) * np.float32(colour_weight)
    return np.hstack([d64, c6]).astype(np.float32), ok
