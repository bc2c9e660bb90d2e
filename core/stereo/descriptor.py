"""The 70-d SURF-BRISK-KAZE descriptor of paper 002 (section 5.4, Eq. 14-18).

``V = (i_1 .. i_64, mu_r/255, mu_g/255, mu_b/255, delta_r/255, delta_g/255, delta_b/255)``:

* ``i_1 .. i_64``: the SURF descriptor (Bay et al., the paper's reference [19]) of every
  keypoint, whichever detector found it. Upright (U-SURF): the two cameras of a pool rig have
  the same roll, so orientation assignment would only add noise. For a keypoint of scale sigma
  the 20 sigma x 20 sigma window is split into 4 x 4 sub-regions; in each, the sums of the Haar
  responses dx, dy (filter side 2 sigma) and of |dx|, |dy| give 4 values; each sub-region is
  weighted by a Gaussian (sigma_w = 3.3 sigma) at its centre; the 64 values are normalised to
  unit length. Vectorised: sigma is quantised to a few levels (ratio ``level_ratio``); per level
  the Haar response images are built once from the integral image and the sub-region sums are
  read from integral images of dx, dy, |dx|, |dy| (every pixel of a sub-region contributes,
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


def haar_images(ii: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Haar wavelet responses dx, dy (H, W) of filter side ``size`` (even, px) at every pixel.

    dx = sum(right half) - sum(left half), dy = sum(bottom half) - sum(top half), from the
    (H+1, W+1) integral image ``ii``; zero where the filter leaves the image.
    """
    h, w = ii.shape[0] - 1, ii.shape[1] - 1
    k = max(size // 2, 1)
    p = k + 1
    iip = cv2.copyMakeBorder(ii, p, p, p, p, cv2.BORDER_REPLICATE)

    def box(dr: int, dc: int, rows: int, cols: int) -> np.ndarray:
        r0, c0 = p + dr, p + dc
        r1, c1 = r0 + rows, c0 + cols
        return (iip[r1:r1 + h, c1:c1 + w] - iip[r0:r0 + h, c1:c1 + w]) - (iip[r1:r1 + h, c0:c0 + w] - iip[r0:r0 + h, c0:c0 + w])

    dx = box(-k, 0, 2 * k, k) - box(-k, -k, 2 * k, k)
    dy = box(0, -k, k, 2 * k) - box(-k, -k, k, 2 * k)
    dx[:k, :] = dx[-k:, :] = 0
    dx[:, :k] = dx[:, -k:] = 0
    dy[:k, :] = dy[-k:, :] = 0
    dy[:, :k] = dy[:, -k:] = 0
    return dx.astype(np.float32), dy.astype(np.float32)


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
    level_ratio: float = 1.3,
    ii: np.ndarray | None = None,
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
    if ii is None:
        scale = 255.0 if g.dtype == np.uint8 else (65535.0 if g.dtype == np.uint16 else 1.0)
        ii = cv2.integral(g.astype(np.float64) / scale, sdepth=cv2.CV_64F)
    lvl, sig = scale_levels(sigma_px, level_ratio)
    # Sub-region grid: 4 x 4 squares of 5 sigma, centres at (-7.5, -2.5, 2.5, 7.5) sigma.
    cen = np.array([-7.5, -2.5, 2.5, 7.5])
    cy, cx = np.meshgrid(cen, cen, indexing="ij")
    cx, cy = cx.ravel(), cy.ravel()                     # (16,) in sigma units, row-major (y, x)
    wgt = np.exp(-(cx**2 + cy**2) / (2 * weight_sigma**2))  # Gaussian at each sub-region centre
    for L in np.unique(lvl):
        sel = np.flatnonzero(lvl == L)
        s = float(sig[L])
        haar = max(2, int(2 * round(s)))
        dx, dy = haar_images(ii, haar)
        half = 10.0 * s + haar / 2.0
        u, v = uv[sel, 0], uv[sel, 1]
        ok = (u - half >= 0) & (u + half <= w - 1) & (v - half >= 0) & (v + half <= h - 1)
        sel, u, v = sel[ok], u[ok], v[ok]
        if len(sel) == 0:
            continue
        ints = [cv2.integral(a, sdepth=cv2.CV_64F) for a in (dx, dy, np.abs(dx), np.abs(dy))]
        sub = 5.0 * s
        # Integer box corners of each sub-region (pixel centres inside the square).
        x0 = np.rint(u[:, None] + (cx[None, :] - 2.5) * s).astype(int)
        y0 = np.rint(v[:, None] + (cy[None, :] - 2.5) * s).astype(int)
        side = max(1, int(round(sub)))
        x1, y1 = x0 + side, y0 + side
        x0 = np.clip(x0, 0, w)
        x1 = np.clip(x1, 0, w)
        y0 = np.clip(y0, 0, h)
        y1 = np.clip(y1, 0, h)
        parts = []
        for I in ints:
            sums = I[y1, x1] - I[y0, x1] - I[y1, x0] + I[y0, x0]   # (n_sel, 16)
            parts.append(sums * wgt[None, :])
        d = np.stack(parts, axis=-1).reshape(len(sel), 64)          # per sub-region: dx, dy, |dx|, |dy|
        norm = np.linalg.norm(d, axis=1, keepdims=True)
        good = norm[:, 0] > 1e-6
        d[good] /= norm[good]
        out[sel] = d.astype(np.float32)
        valid[sel] = good
    return out, valid


def colour6(colour_bgr: np.ndarray, uv_px: np.ndarray, mode: str = "std") -> np.ndarray:
    """The 6-d colour vector of Eq. 14-17 at keypoints ``uv_px`` (N, 2).

    (mu_r, mu_g, mu_b) / 255 and (delta_r, delta_g, delta_b) / 255 over the 3 x 3 neighbourhood
    (n_c = 9, population variance as in Eq. 15). ``mode="paper"``: delta = variance (Eq. 16 as
    printed); ``mode="std"``: delta = standard deviation.
    """
    img = np.asarray(colour_bgr)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    f = img[..., :3].astype(np.float32)
    if img.dtype == np.uint16:
        f *= 255.0 / 65535.0
    mean = cv2.blur(f, (3, 3), borderType=cv2.BORDER_REFLECT)
    mean2 = cv2.blur(f * f, (3, 3), borderType=cv2.BORDER_REFLECT)
    var = np.maximum(mean2 - mean * mean, 0)
    h, w = f.shape[:2]
    uv = np.asarray(uv_px, float).reshape(-1, 2)
    iu = np.clip(np.rint(uv[:, 0]).astype(int), 0, w - 1)
    iv = np.clip(np.rint(uv[:, 1]).astype(int), 0, h - 1)
    mu = mean[iv, iu][:, ::-1]            # BGR -> (r, g, b)
    dv = var[iv, iu][:, ::-1]
    if mode == "std":
        dv = np.sqrt(dv)
    elif mode != "paper":
        raise ValueError(f"colour mode must be 'paper' or 'std', got {mode!r}")
    return np.column_stack([mu / 255.0, dv / 255.0]).astype(np.float32)


def descriptor70(
    grey: np.ndarray,
    colour_bgr: np.ndarray,
    uv_px: np.ndarray,
    sigma_px: np.ndarray,
    colour_mode: str = "std",
    colour_weight: float = 1.0,
    level_ratio: float = 1.3,
) -> tuple[np.ndarray, np.ndarray]:
    """The 70-d descriptor V of Eq. 18: (N, 70) float32 and the valid mask (N,)."""
    d64, ok = surf64(grey, uv_px, sigma_px, level_ratio)
    if colour_weight == 0:
        return np.hstack([d64, np.zeros((len(d64), 6), np.float32)]), ok
    c6 = colour6(colour_bgr, uv_px, colour_mode) * np.float32(colour_weight)
    return np.hstack([d64, c6]).astype(np.float32), ok
