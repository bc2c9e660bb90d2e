"""Arc centreline (paper 003, section 4): fixed arc ROI, improved Otsu, parabola, U_p.

The camera is fixed to the torch, so the arc under the tungsten needle always lies in the
same image region (ROI1). Inside it:

1. improved Otsu: T_r = r * T with T the Otsu threshold of the ROI and r = 1.4 (Eq. 1), which
   keeps the arc core and rejects the bright pool and plate the plain Otsu threshold takes in;
2. morphology (opening then closing, elliptical kernel) to smooth the arc region;
3. edge pixels of the arc region: the paper fits all perimeter pixels; by default here the
   *upper* boundary (one point per column, refined to sub-pixel by linear interpolation of the
   threshold crossing) because the lower part of the arc merges into the pool; pixels on the ROI
   border are dropped either way;
4. least-squares parabola v = a0 + a1 u + a2 u^2 (Eq. 2-5), with one pass of 3-sigma residual
   rejection;
5. arc centreline U_p = -a1 / (2 a2) (Eq. 6), in full-image pixels.

``locate_arc_roi`` finds ROI1 once per sensor from the brightest blob; the technician
confirms it (GUI) or passes ``--arc-roi``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

Rect = tuple[int, int, int, int]


@dataclass
class ArcResult:
    """Arc centreline of one frame. Pixel coordinates are full-image (u, v)."""

    ok: bool
    u_p_px: float = float("nan")          #: arc centreline column U_p
    coeffs: tuple[float, float, float] = (float("nan"),) * 3  #: (a0, a1, a2) of v(u), full-image px
    otsu_threshold: float = float("nan")  #: T (DN)
    threshold: float = float("nan")       #: T_r = r T (DN)
    edge_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  #: (N, 2) u, v used in the fit
    rms_px: float = float("nan")          #: fit residual RMS
    reason: str = ""
    mask: np.ndarray | None = None        #: binary arc region of the ROI (for display)


def clip_rect(rect: Rect, shape: tuple[int, ...]) -> Rect:
    """Clip (x, y, w, h) to an image of ``shape`` (H, W[, C])."""
    x, y, w, h = (int(round(v)) for v in rect)
    H, W = shape[:2]
    x0, y0 = max(0, x), max(0, y)
    x1, y1 = min(W, x + w), min(H, y + h)
    return (x0, y0, max(0, x1 - x0), max(0, y1 - y0))


def to_gray(image: np.ndarray) -> np.ndarray:
    """Grey view of a BGR or grey image (uint8/uint16 kept)."""
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image


def locate_arc_roi(image: np.ndarray, height_above_px: int | None = None) -> Rect:
    """ROI1 from the brightest blob: the arc core's bounding box, widened to hold the arc's
    flanks (x 1.6) and raised to include the needle tip.

    The ROI's bottom is set at 85 % of the blob's height so that the arc's lower part, where it
    merges into the pool, stays out (the parabola is fitted to the bell).
    """
    g = to_gray(image)
    small = cv2.GaussianBlur(g, (0, 0), 3)
    peak = float(small.max())
    if peak <= 0:
        raise ValueError("the image is black: no arc to locate")
    mask = (small >= 0.92 * peak).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        raise ValueError("no bright blob found")
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x, y, w, h = (int(v) for v in stats[k, :4])
    cx = x + w / 2.0
    ww = int(w * 1.6) + 16
    up = int(height_above_px if height_above_px is not None else max(20, 0.5 * h))
    y0 = y - up
    hh = up + int(0.85 * h)
    return clip_rect((int(cx - ww / 2), y0, ww, hh), g.shape)


def improved_otsu(region: np.ndarray, r: float = 1.4) -> tuple[float, float]:
    """(T, T_r): the Otsu threshold of ``region`` and the improved threshold r * T (Eq. 1).

    T_r is capped just below the maximum count so that a saturated arc core stays foreground.
    """
    reg = np.ascontiguousarray(region)
    if reg.dtype != np.uint8:
        scale = 255.0 / max(1.0, float(reg.max()))
        t8, _ = cv2.threshold((reg * scale).astype(np.uint8), 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
        t = t8 / scale
        top = float(reg.max())
    else:
        t, _ = cv2.threshold(reg, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
        top = 255.0
    tr = min(r * float(t), top - 1.0)
    return float(t), float(tr)


def _upper_edge(reg: np.ndarray, mask: np.ndarray, tr: float) -> np.ndarray:
    """First foreground row per column, refined by interpolating the threshold crossing."""
    h, w = mask.shape
    has = mask.any(axis=0)
    first = np.argmax(mask, axis=0)
    cols = np.nonzero(has & (first > 0))[0]
    if len(cols) == 0:
        return np.zeros((0, 2))
    rows = first[cols]
    i1 = reg[rows, cols].astype(np.float64)
    i0 = reg[rows - 1, cols].astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(i1 > i0, (tr - i0) / (i1 - i0), 1.0)
    frac = np.clip(frac, 0.0, 1.0)
    v = rows - 1 + frac
    return np.column_stack([cols.astype(np.float64), v])


def _perimeter(mask: np.ndarray) -> np.ndarray:
    """All perimeter pixels of the region (the paper's edge-pixel search)."""
    er = cv2.erode(mask, np.ones((3, 3), np.uint8))
    v, u = np.nonzero(mask & ~er.astype(bool))
    return np.column_stack([u.astype(np.float64), v.astype(np.float64)])


def _quadratic_lsq(x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Least-squares [c0, c1, c2] of v = c0 + c1 x + c2 x^2, from the normal equations of the
    scaled abscissa (x / its RMS: well conditioned) solved by Cramer's rule.

    Deliberately free of LAPACK/BLAS: ``np.linalg.lstsq`` wakes OpenBLAS's worker threads, which
    then spin for milliseconds after every call - on a loaded 2-core machine that cost 3.5 ms
    of CPU and 5 ms of wall time per frame (measured), for a 3-unknown problem."""
    s = float(np.sqrt(np.mean(x * x))) or 1.0
    t = x / s
    t2 = t * t
    n, S1, S2, S3, S4 = float(len(t)), float(t.sum()), float(t2.sum()), float((t2 * t).sum()), float((t2 * t2).sum())
    T0, T1, T2 = float(v.sum()), float((v * t).sum()), float((v * t2).sum())
    M = ((n, S1, S2), (S1, S2, S3), (S2, S3, S4))

    def det(m) -> float:
        return (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))

    D = det(M)
    if abs(D) < 1e-12 * max(1.0, n) ** 3:
        return np.array([float(v.mean()), 0.0, 0.0])
    rhs = (T0, T1, T2)
    c = [det(tuple(tuple(rhs[r] if k == j else M[r][k] for k in range(3)) for r in range(3))) / D for j in range(3)]
    return np.array([c[0], c[1] / s, c[2] / (s * s)])


def fit_parabola(points: np.ndarray, reject_sigma: float = 3.0) -> tuple[np.ndarray, float, np.ndarray]:
    """Least-squares v = a0 + a1 u + a2 u^2 (Eq. 2-5) with one 3-sigma rejection pass.

    Returns (coeffs [a0, a1, a2], residual RMS px, inlier mask).
    """
    u, v = points[:, 0], points[:, 1]
    uc = u.mean()
    keep = np.ones(len(u), bool)
    for _ in range(2):
        c = _quadratic_lsq(u[keep] - uc, v[keep])
        res = v - (c[0] + c[1] * (u - uc) + c[2] * (u - uc) ** 2)
        s = 1.4826 * np.median(np.abs(res[keep])) + 1e-6
        new_keep = np.abs(res) <= max(reject_sigma * s, 0.75)
        if new_keep.sum() < 5 or np.array_equal(new_keep, keep):
            break
        keep = new_keep
    rms = float(np.sqrt(np.mean(res[keep] ** 2)))
    # back to v = a0 + a1 u + a2 u^2 in absolute u
    a2 = c[2]
    a1 = c[1] - 2 * c[2] * uc
    a0 = c[0] - c[1] * uc + c[2] * uc ** 2
    return np.array([a0, a1, a2]), rms, keep


def arc_centreline(gray: np.ndarray, roi: Rect, r: float = 1.4, morph_px: int = 5,
                   edge: str = "upper", min_points: int = 20, keep_mask: bool = False) -> ArcResult:
    """Arc centreline U_p of a (denoised) grey image inside ROI1.

    Args:
        gray: full grey image (or a larger crop whose origin is (0, 0) of ``roi``'s frame).
        roi: ROI1 (x, y, w, h) in px.
        r: Otsu multiplier (1.4 in the paper).
        morph_px: size of the morphological smoothing kernel.
        edge: "upper" (default, see module docstring) or "perimeter" (the paper's).
    """
    x, y, w, h = clip_rect(roi, gray.shape)
    if w < 8 or h < 8:
        return ArcResult(False, reason="arc ROI is empty or outside the image")
    reg = gray[y:y + h, x:x + w]
    t, tr = improved_otsu(reg, r)
    mask = (reg > tr).astype(np.uint8)
    if morph_px > 1:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (morph_px, morph_px))
        mask = cv2.morphologyEx(cv2.morphologyEx(mask, cv2.MORPH_OPEN, k), cv2.MORPH_CLOSE, k)
    # keep the largest component (the arc), drop spatter
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return ArcResult(False, otsu_threshold=t, threshold=tr, reason="no arc above the improved Otsu threshold")
    kbest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    mask = (lab == kbest)
    pts = _upper_edge(reg, mask, tr) if edge == "upper" else _perimeter(mask.astype(np.uint8))
    if len(pts):  # drop points on the ROI border (the ROI cut, not the arc's edge)
        b = 1.5
        on = (pts[:, 0] < b) | (pts[:, 0] > w - 1 - b) | (pts[:, 1] < b) | (pts[:, 1] > h - 1 - b)
        pts = pts[~on]
    if len(pts) < min_points:
        return ArcResult(False, otsu_threshold=t, threshold=tr, reason="too few arc edge pixels",
                         mask=mask if keep_mask else None)
    pts = pts + np.array([x, y], float)
    coeffs, rms, keep = fit_parabola(pts)
    a0, a1, a2 = (float(c) for c in coeffs)
    if abs(a2) < 1e-6:
        return ArcResult(False, coeffs=(a0, a1, a2), otsu_threshold=t, threshold=tr,
                         edge_points=pts, rms_px=rms, reason="arc edge is not curved")
    up = -a1 / (2 * a2)
    ok = x <= up <= x + w
    return ArcResult(ok, up, (a0, a1, a2), t, tr, pts[keep], rms,
                     "" if ok else "arc vertex outside the arc ROI", mask if keep_mask else None)
