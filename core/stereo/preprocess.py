"""Pre-processing of arc-lit weld-pool images (paper 002 section 4).

The paper names the steps (grey-level transformation, image filtering, edge detection) without
parameters; what is done here, per image:

1. **Grey-level transformation**: BGR -> grey (ITU-R 601 weights), then a contrast stretch
   between the 1st and 99.5th percentile of the unsaturated pixels and a gamma of 0.8 that
   lifts the dim plate next to the glowing pool.
2. **Filtering**: a 3x3 median (removes hot pixels and the finest spatter streaks without
   moving edges), then a light Gaussian (sigma 0.6 px) against sensor noise.
3. **Glare mask**: pixels at or near saturation in any channel (arc column, specular
   highlights, spatter cores) grown by ``glare_dilate_px``. Highlights are view dependent, so
   features on them are mismatches by construction; no keypoint is kept there.
4. **Pool region and edge**: Otsu threshold of the blurred grey image, the largest connected
   bright region (the pool with the arc), its outer contour (Canny edges of the region mask give
   the same contour; the contour is kept as a polygon for display), and a region of interest =
   that region's bounding box grown by ``roi_margin_px`` (features are detected only there,
   which keeps the plate just outside the pool for the plate reference).

Everything is in the image's own pixel frame (u = column, v = row).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from core.errors import InputError


@dataclass
class Preprocessed:
    """One pre-processed image.

    Attributes:
        grey: HxW uint8 image for the detectors (stretched, filtered).
        colour: HxWx3 uint8 BGR original (the colour descriptor uses the raw colours, Eq. 14-17).
        glare: HxW bool, True where the image is (near) saturated, grown.
        feature_mask: HxW uint8, 255 where keypoints may be kept (ROI and not glare).
        roi: (x, y, w, h) px of the region of interest.
        pool_contour: (K, 2) px outer contour of the bright pool region (may be empty).
        bright_fraction: fraction of the image in the bright pool region.
        pool_region: HxW bool, the bright pool region (with the arc).
        grey_raw: HxW uint8 grey (ITU-R 601) of the original colours, before the stretch.
    """

    grey: np.ndarray
    colour: np.ndarray
    glare: np.ndarray
    feature_mask: np.ndarray
    roi: tuple[int, int, int, int]
    pool_contour: np.ndarray
    bright_fraction: float
    pool_region: np.ndarray | None = None
    grey_raw: np.ndarray | None = None


def to_bgr8(image: np.ndarray, what: str = "image") -> np.ndarray:
    """Return a HxWx3 uint8 BGR view of a grey/BGR uint8/uint16 image (raises InputError)."""
    img = np.asarray(image)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise InputError(f"The {what} has shape {img.shape}; expected a grey or colour (BGR) image.")
    img = img[..., :3]
    if img.dtype == np.uint16:
        top = max(int(img.max()), 1)
        bits = max(8, int(np.ceil(np.log2(top + 1))))
        img = (img.astype(np.float32) * (255.0 / (2**bits - 1))).round().astype(np.uint8)
    elif img.dtype != np.uint8:
        f = img.astype(np.float32)
        if f.max() <= 1.0:
            f = f * 255.0
        img = np.clip(f, 0, 255).round().astype(np.uint8)
    return np.ascontiguousarray(img)


def _otsu(hist: np.ndarray) -> float:
    """Otsu's threshold of a 256-bin histogram (maximum between-class variance)."""
    p = hist.astype(float) / max(float(hist.sum()), 1.0)
    omega = np.cumsum(p)
    mu = np.cumsum(p * np.arange(256))
    mu_t = mu[-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        sb = (mu_t * omega - mu) ** 2 / (omega * (1.0 - omega))
    sb = np.nan_to_num(sb, nan=0.0, posinf=0.0)
    return float(np.argmax(sb))


def preprocess(
    image: np.ndarray,
    saturation_dn: int = 250,
    glare_dilate_px: int = 4,
    roi_margin_px: int = 30,
    gamma: float = 0.8,
    what: str = "image",
) -> Preprocessed:
    """Pre-process one arc-lit pool image (see the module docstring for the steps).

    Args:
        image: HxW grey or HxWx3 BGR, uint8 or uint16.
        saturation_dn: 8-bit level from which a pixel counts as saturated glare.
        glare_dilate_px: growth of the glare mask (px).
        roi_margin_px: margin around the bright pool region (px).
        gamma: gamma of the grey-level transformation (< 1 lifts dark areas).
        what: name of the image in error messages (e.g. "left image L.png").
    """
    bgr = to_bgr8(image, what)
    h, w = bgr.shape[:2]
    grey0 = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    b, g, r = cv2.split(bgr)
    sat = cv2.max(cv2.max(b, g), r) >= saturation_dn
    if glare_dilate_px > 0 and sat.any():
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * glare_dilate_px + 1, 2 * glare_dilate_px + 1))
        glare = cv2.dilate(sat.astype(np.uint8), k) > 0
    else:
        glare = sat
    # 1. grey-level transformation (stretch on unsaturated pixels, gamma)
    unsat_mask = (~sat).astype(np.uint8)
    hist = cv2.calcHist([grey0], [0], unsat_mask, [256], [0, 256]).ravel().astype(float)
    if hist.sum() == 0:
        hist = cv2.calcHist([grey0], [0], None, [256], [0, 256]).ravel().astype(float)
    cdf = np.cumsum(hist) / max(hist.sum(), 1.0)
    lo = float(np.searchsorted(cdf, 0.01))
    hi = float(np.searchsorted(cdf, 0.995))
    if hi - lo < 1.0:
        hi = lo + 1.0
    lut = np.clip((np.arange(256, dtype=np.float32) - lo) / (hi - lo), 0, 1) ** gamma * 255.0
    grey = cv2.LUT(grey0, lut.round().astype(np.uint8))
    # 2. filtering
    grey = cv2.medianBlur(grey, 3)
    grey = cv2.GaussianBlur(grey, (0, 0), 0.6)
    # 4. pool region (Otsu on a blurred copy), its contour and the ROI
    # Otsu on the unsaturated pixels only (the arc would otherwise take the threshold); the
    # glare itself belongs to the bright region (the arc stands on the pool).
    blur = cv2.GaussianBlur(grey0, (0, 0), 3.0)
    hb = cv2.calcHist([blur], [0], (~glare).astype(np.uint8), [256], [0, 256]).ravel()
    thr = _otsu(hb) if hb.sum() >= 16 else 127.0
    bright = (((blur > thr) | glare).astype(np.uint8)) * 255
    bright = cv2.morphologyEx(bright, cv2.MORPH_OPEN, np.ones((5, 5), np.uint8))
    n, lab, stats, _ = cv2.connectedComponentsWithStats(bright, connectivity=8)
    contour = np.zeros((0, 2))
    region = np.zeros((h, w), np.uint8)
    if n > 1:
        best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        region = (lab == best).astype(np.uint8) * 255
        region = cv2.morphologyEx(region, cv2.MORPH_CLOSE, np.ones((9, 9), np.uint8))
        x, y, bw, bh = (int(v) for v in stats[best, :4])
        frac = float(stats[best, cv2.CC_STAT_AREA]) / (h * w)
        edges = cv2.Canny(region, 50, 150)
        cs, _ = cv2.findContours(edges, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        if cs:
            contour = max(cs, key=cv2.contourArea).reshape(-1, 2).astype(float)
        m = roi_margin_px
        x0, y0 = max(0, x - m), max(0, y - m)
        x1, y1 = min(w, x + bw + m), min(h, y + bh + m)
        roi = (x0, y0, x1 - x0, y1 - y0)
    else:
        frac = 0.0
        roi = (0, 0, w, h)
    mask = np.zeros((h, w), np.uint8)
    x0, y0, rw, rh = roi
    mask[y0:y0 + rh, x0:x0 + rw] = 255
    mask[glare] = 0
    return Preprocessed(grey, bgr, glare, mask, roi, contour, frac, region > 0, grey0)
