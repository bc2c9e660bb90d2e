"""Seam point inside ROI2: filtering, threshold, Canny edge, three-point curvature (paper 003, 5.3).

The seam is darker than the plate around it, and where it meets the pool the molten metal
fills the gap, so the dark gap ends in a tip: the concave feature of Fig. 12. In ROI2 (plus a
margin):

1. filtering: a morphological black-hat with a horizontal line element wider than the gap
   (closing minus image) keeps dark features narrower than the element - the seam - and
   removes the plate's brightness gradient along the seam (the paper's remark in section 5);
2. threshold segmentation: Otsu on the black-hat response, opening, and the largest connected
   region that reaches the lower half of the ROI (the seam comes from below);
3. Canny edge of that region: a single-pixel edge without pseudo-edges; ordered by tracing
   the region boundary, keeping only boundary pixels Canny marked (this drops the ROI cut);
4. three-point curvature with n = 3 (Eq. 7-8, read with the usual typo corrected):
   x' = x[i+n] - x[i-n], x'' = x[i+n] + x[i-n] - 2 x[i] (same for y),
   k = |x' y'' - y' x''| / (x'^2 + y'^2)^(3/2);
   (with these undivided differences k is a quarter of the geometric curvature, whatever the
   point spacing and n; ``three_point_curvature`` returns 4 k, i.e. 1/px, which leaves the
   maximum where it is); the seam point is the pixel of maximum curvature: the tip of the gap
   (Fig. 16).

Beyond the paper: the tip is pixel-quantised, so the seam column is refined to sub-pixel by
a line fitted to the black-hat-weighted centre of the gap in the rows just below the tip,
evaluated at the tip's row. Their agreement, the gap width and the curvature peak's
prominence feed the frame's confidence.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

Rect = tuple[int, int, int, int]


@dataclass
class SeamPointResult:
    """Seam point of one frame (full-image px)."""

    ok: bool
    u_px: float = float("nan")          #: refined seam column at the tip row
    v_px: float = float("nan")          #: tip row
    tip_u_px: float = float("nan")      #: the curvature maximum (the paper's seam point)
    tip_v_px: float = float("nan")
    gap_px: float = float("nan")        #: median width of the dark gap below the tip
    line_rms_px: float = float("nan")   #: residual of the gap centre-line fit
    prominence: float = 0.0             #: curvature peak / strongest peak elsewhere on the contour
    quality: float = 0.0                #: 0..1 confidence of this stage
    reason: str = ""
    contour: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))   #: ordered edge pixels (u, v)
    curvature: np.ndarray = field(default_factory=lambda: np.zeros(0))      #: k per contour pixel
    edges: np.ndarray | None = None     #: Canny edge image of the crop (display)
    crop: Rect | None = None            #: the analysed region (ROI2 + margin)


def three_point_curvature(points: np.ndarray, n: int = 3) -> np.ndarray:
    """Curvature of an ordered pixel contour by the three-point method (Eq. 7-8).

    Args:
        points: (m, 2) ordered (x, y) px of an open contour.
        n: point spacing (3 in the paper). The first and last n points get 0.
    Returns:
        (m,) curvature in 1/px (4 x the paper's expression, which is the curvature / 4); 1/R on
        a circle of radius R.
    """
    p = np.asarray(points, np.float64)
    m = len(p)
    k = np.zeros(m)
    if m < 2 * n + 1:
        return k
    x, y = p[:, 0], p[:, 1]
    xp = x[2 * n:] - x[:-2 * n]
    yp = y[2 * n:] - y[:-2 * n]
    xpp = x[2 * n:] + x[:-2 * n] - 2 * x[n:-n]
    ypp = y[2 * n:] + y[:-2 * n] - 2 * y[n:-n]
    den = (xp * xp + yp * yp) ** 1.5
    with np.errstate(divide="ignore", invalid="ignore"):
        k[n:-n] = np.where(den > 0, 4.0 * np.abs(xp * ypp - yp * xpp) / den, 0.0)
    return k


def _line_lsq(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares (intercept at x = 0, slope) of y = c0 + c1 x, in closed form (no LAPACK /
    BLAS call: see ``core.seam.arc._quadratic_lsq`` for why)."""
    xm, ym = float(x.mean()), float(y.mean())
    dx = x - xm
    sxx = float((dx * dx).sum())
    c1 = float((dx * (y - ym)).sum()) / sxx if sxx > 0 else 0.0
    return ym - c1 * xm, c1


def _ordered_edge(mask: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Boundary of ``mask`` traced in order, restricted to Canny edge pixels, as one open
    curve (the longest run of consecutive edge pixels on the closed boundary)."""
    cs, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not cs:
        return np.zeros((0, 2))
    c = max(cs, key=len).reshape(-1, 2)
    ed = cv2.dilate(edges, np.ones((3, 3), np.uint8)) > 0
    on = ed[c[:, 1], c[:, 0]]
    h, w = mask.shape
    on &= (c[:, 0] > 0) & (c[:, 0] < w - 1) & (c[:, 1] > 0) & (c[:, 1] < h - 1)
    if on.all():
        return c.astype(np.float64)
    # rotate so the closed boundary starts at a gap, then take the longest run of edge pixels
    start = int(np.argmin(on))
    c, on = np.roll(c, -start, axis=0), np.roll(on, -start)
    d = np.diff(np.concatenate([[0], on.astype(np.int8), [0]]))
    starts, ends = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]
    if len(starts) == 0:
        return np.zeros((0, 2))
    j = int(np.argmax(ends - starts))
    return c[starts[j]:ends[j]].astype(np.float64)


def seam_point(gray: np.ndarray, roi2: Rect, n: int = 3, margin_px: int = 16, blackhat_px: int = 31,
               min_gap_px: float = 2.0, max_gap_px: float = 26.0, keep_debug: bool = False) -> SeamPointResult:
    """Seam point of a (denoised) grey image in ROI2 (see the module docstring).

    Args:
        roi2: ROI2 (x, y, w, h) px from ``core.seam.seam_roi``.
        n: curvature point spacing (3).
        margin_px: ROI2 is widened by this margin on every side (ROI2 is a mean window).
        blackhat_px: width of the horizontal black-hat element; must exceed the gap width.
        min_gap_px, max_gap_px: plausible gap width range (the frame is rejected outside it).
    """
    H, W = gray.shape[:2]
    x, y, w, h = roi2
    x0, y0 = max(0, x - margin_px), max(0, y - margin_px)
    x1, y1 = min(W, x + w + margin_px), min(H, y + h + margin_px)
    crop_rect = (x0, y0, x1 - x0, y1 - y0)
    if x1 - x0 < 16 or y1 - y0 < 16:
        return SeamPointResult(False, reason="ROI2 is outside the image", crop=crop_rect)
    crop = gray[y0:y1, x0:x1]
    if crop.dtype != np.uint8:
        crop = cv2.convertScaleAbs(crop, alpha=255.0 / max(1.0, float(crop.max())))
    k = cv2.getStructuringElement(cv2.MORPH_RECT, (blackhat_px, 1))
    bh = cv2.morphologyEx(crop, cv2.MORPH_BLACKHAT, k)
    if int(bh.max()) < 12:
        return SeamPointResult(False, reason="no dark seam in ROI2", crop=crop_rect)
    t, mask = cv2.threshold(bh, 0, 1, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    t = max(t, 8.0)
    mask = (bh > t).astype(np.uint8)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    nlab, lab, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    ch, cw = mask.shape
    best, best_score = 0, 0.0
    for j in range(1, nlab):
        top, hh, area = stats[j, cv2.CC_STAT_TOP], stats[j, cv2.CC_STAT_HEIGHT], stats[j, cv2.CC_STAT_AREA]
        ww = stats[j, cv2.CC_STAT_WIDTH]
        if top + hh < ch * 0.5 or hh < 20:  # the seam comes up from below and is long
            continue
        score = hh * min(1.0, area / max(1.0, hh * min_gap_px)) / max(1.0, ww / max_gap_px)
        if score > best_score:
            best, best_score = j, score
    if best == 0:
        return SeamPointResult(False, reason="no seam-shaped dark region in ROI2", crop=crop_rect)
    region = (lab == best).astype(np.uint8)
    edges = cv2.Canny(region * 255, 50, 150)
    contour = _ordered_edge(region, edges)
    if len(contour) < 4 * n + 4:
        return SeamPointResult(False, reason="seam edge too short", crop=crop_rect,
                               edges=edges if keep_debug else None)
    kappa = three_point_curvature(contour, n)
    # the tip is near the region's top; restrict the search to the upper half of the region
    top_v = float(contour[:, 1].min())
    cand = contour[:, 1] <= top_v + max(8.0, 0.25 * (contour[:, 1].max() - top_v))
    kk = np.where(cand, kappa, 0.0)
    i = int(np.argmax(kk))
    # the peak's centre: a flat-topped tip has two curvature corners; the curvature-weighted
    # centroid of the peak (k > half the maximum, within 3n contour steps) sits between them
    lo, hi = max(0, i - 3 * n), min(len(contour), i + 3 * n + 1)
    seg = kk[lo:hi]
    wpk = np.where(seg >= 0.5 * kk[i], seg, 0.0)
    tip = (contour[lo:hi] * wpk[:, None]).sum(axis=0) / max(wpk.sum(), 1e-12)
    far = np.abs(np.arange(len(contour)) - i) > 3 * n
    rest = kappa[far & ~cand] if np.any(far & ~cand) else np.zeros(1)
    prominence = float(kk[i] / max(float(rest.max()) if rest.size else 0.0, 1e-3))

    # --- sub-pixel refinement: gap centre-line below the tip
    tv, tu = int(round(tip[1])), int(round(tip[0]))
    r0, r1 = tv + 4, min(ch, tv + 4 + 56)
    rows = np.arange(r0, r1)
    cols = np.arange(cw)
    sub_mask = region[r0:r1]
    wts = bh[r0:r1].astype(np.float64) * cv2.dilate(sub_mask, np.ones((1, 5), np.uint8))
    s = wts.sum(axis=1)
    good = s > 0
    widths = sub_mask.sum(axis=1)
    ok_rows = good & (widths >= 1)
    if ok_rows.sum() >= 8:
        uc = (wts[ok_rows] * cols).sum(axis=1) / s[ok_rows]
        dv = rows[ok_rows].astype(np.float64) - tv
        coef = _line_lsq(dv, uc)
        res = uc - (coef[0] + coef[1] * dv)
        mad = 1.4826 * np.median(np.abs(res)) + 1e-6
        keep = np.abs(res) < max(3 * mad, 0.5)
        if keep.sum() >= 6:
            coef = _line_lsq(dv[keep], uc[keep])
            res = uc[keep] - (coef[0] + coef[1] * dv[keep])
        u_ref = float(coef[0])
        rms = float(np.sqrt(np.mean(res ** 2)))
        gap = float(np.median(widths[ok_rows]))
    else:
        u_ref, rms, gap = float(tip[0]), float("inf"), float(np.median(widths)) if len(widths) else 0.0

    du = abs(u_ref - tip[0])
    q_agree = float(np.exp(-(du / 2.5) ** 2))
    q_line = float(np.exp(-(rms / 1.5) ** 2)) if np.isfinite(rms) else 0.0
    q_gap = 1.0 if min_gap_px <= gap <= max_gap_px else 0.0
    q_prom = float(np.clip((prominence - 1.0) / 1.0, 0.0, 1.0))
    quality = min(q_agree, q_line, q_gap, max(q_prom, 0.3))
    reason = ""
    if q_gap == 0.0:
        reason = f"gap width {gap:.1f} px outside {min_gap_px:.0f}-{max_gap_px:.0f} px"
    elif q_agree < 0.5:
        reason = f"tip and gap centre disagree by {du:.1f} px"
    elif q_line < 0.5:
        reason = "the gap is not straight below the tip"
    elif quality < 0.5:
        reason = f"weak tip (curvature peak only {prominence:.1f}x the next one)"
    return SeamPointResult(
        ok=quality > 0.0, u_px=u_ref + x0, v_px=float(tip[1]) + y0, tip_u_px=float(tip[0]) + x0,
        tip_v_px=float(tip[1]) + y0, gap_px=gap, line_rms_px=rms, prominence=prominence, quality=quality,
        reason=reason, contour=contour + np.array([x0, y0]), curvature=kappa,
        edges=edges if keep_debug else None, crop=crop_rect,
    )
