"""Circle-grid finder that survives clutter: ``find_circle_grid(grey, spec, fast)``.

``cv2.findCirclesGrid`` fails as soon as a few extra dark blobs (background objects, a hand,
print marks) sit near the grid, even when every dot was detected. The finder tries, in turn
(stopping at the first success):

1. ``findCirclesGrid`` with the size-scaled blob detector of ``core.calib.detect``
   (``blob_detector_for``), plain grid search; in ``fast`` (live preview) mode it stops here;
2. the same with ``CALIB_CB_CLUSTERING``;
3. OpenCV's default ``SimpleBlobDetector`` (its tighter area limits drop large clutter), plain,
   then with ``CALIB_CB_CLUSTERING``;
4. candidate pruning: the blobs of detector 1 are ranked by how little they look like a grid
   dot (size against their neighbours' median size, distance to their nearest neighbour
   against the typical spacing); the grid search then runs on a clean synthetic image that
   shows only the kept blobs (drawn at their sub-pixel centres), dropping the most
   doubtful blob after each failure, up to ``MAX_PRUNE`` blobs. The grid found there is
   mapped back to the measured blob centres (nothing is re-measured on the synthetic image).

Then (unless ``fast`` or ``refine=False``) every centre is re-measured by ``refine_centres``.

On QA's 15 clean 1280x1024 views of acircles_4x11_20mm (``/tmp/q3/sets/sxga_acircles``) the
old finder found 10, this one 15 (steps 3-4 rescue the rest), with centres 0.006-0.012 px
rms from the true ellipse centroids against 0.013-0.054 px for the blob detector's. Time per
view (best of 5, loaded machine): 35-70 ms for steps 1-2 as before, up to 160 ms when step 4
is needed, plus ~45 ms for the refinement of 44 dots.

Returned points are dot centres (px, (u, v), origin at the top-left pixel centre) in
``spec.object_points()`` order, exactly as ``core.calib.detect._detect_circles`` orders them:
asymmetric grids in OpenCV's order (which is unique for OpenCV's layout); symmetric grids
read from the printed side (handedness flipped if needed) and started at the end nearer the
image's top-left corner (their half-turn is ambiguous; the caller marks the detection
``orientation_ambiguous``).
"""
from __future__ import annotations

import cv2
import numpy as np

from calibration_targets.spec import TargetSpec

#: Most candidate blobs that pruning (step 4) removes before giving up.
MAX_PRUNE = 8
#: Sub-pixel bits for drawing the synthetic image.
_SHIFT = 4


def _flags(spec: TargetSpec) -> int:
    return cv2.CALIB_CB_ASYMMETRIC_GRID if spec.kind == "acircles" else cv2.CALIB_CB_SYMMETRIC_GRID


def _grid(image: np.ndarray, spec: TargetSpec, flags: int, detector=None) -> np.ndarray | None:
    try:
        if detector is None:
            ok, c = cv2.findCirclesGrid(image, spec.pattern_size, flags=flags)
        else:
            ok, c = cv2.findCirclesGrid(image, spec.pattern_size, flags=flags, blobDetector=detector)
    except cv2.error:
        return None
    if not ok or c is None or len(c) != spec.n_points:
        return None
    return c.reshape(-1, 2).astype(np.float64)


def _handedness(g: np.ndarray) -> float:
    a = g[0, -1] - g[0, 0]
    b = g[-1, 0] - g[0, 0]
    return float(a[0] * b[1] - a[1] * b[0])


def order_like_detect(pts: np.ndarray, spec: TargetSpec) -> np.ndarray:
    """Grid points (N, 2) from ``findCirclesGrid`` -> the order ``_detect_circles`` returns."""
    if spec.kind != "circles":
        return np.asarray(pts, float).copy()
    g = np.asarray(pts, float).reshape(spec.rows, spec.cols, 2)
    if _handedness(g) < 0:
        g = g[:, ::-1]
    if g[-1, -1].sum() < g[0, 0].sum():
        g = g[::-1, ::-1]
    return g.reshape(-1, 2).copy()


def doubt_scores(xy: np.ndarray, size: np.ndarray, k: int = 4) -> np.ndarray:
    """How little each blob looks like a grid dot (larger = more doubtful), unitless.

    |log(size / median size of its k nearest neighbours)| plus the excess of its nearest-
    neighbour distance over 1.8 x the median nearest-neighbour distance (in units of that median).
    """
    n = len(xy)
    if n < 3:
        return np.zeros(n)
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2) + np.eye(n) * 1e12
    nn = np.sort(d, axis=1)[:, :min(k, n - 1)]
    idx = np.argsort(d, axis=1)[:, :min(k, n - 1)]
    ref = np.median(size[idx], axis=1)
    s_size = np.abs(np.log(np.maximum(size, 1e-3) / np.maximum(ref, 1e-3)))
    med_nn = float(np.median(nn[:, 0]))
    s_iso = np.maximum(nn[:, 0] / max(med_nn, 1e-6) - 1.8, 0.0)
    return s_size + s_iso


def _synthetic(shape: tuple[int, int], xy: np.ndarray, radius: np.ndarray) -> np.ndarray:
    img = np.full(shape, 255, np.uint8)
    f = 1 << _SHIFT
    for (x, y), r in zip(xy, radius):
        cv2.circle(img, (int(round(x * f)), int(round(y * f))), int(round(r * f)), 0, -1, cv2.LINE_AA, _SHIFT)
    return img


def _grid_from_candidates(shape: tuple[int, int], xy: np.ndarray, size: np.ndarray, spec: TargetSpec,
                          max_prune: int = MAX_PRUNE) -> np.ndarray | None:
    """Step 4 of the module docstring: grid search on synthetic images of pruned candidates."""
    keep = np.arange(len(xy))
    base = _flags(spec)
    for _ in range(max_prune + 1):
        if len(keep) < spec.n_points:
            return None
        p, s = xy[keep], size[keep]
        d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(len(p)) * 1e12
        nn = d.min(axis=1)
        radius = np.clip(0.5 * s, 2.0, 0.35 * nn)           # never let two drawn dots touch
        img = _synthetic(shape, p, radius)
        det = _uniform_detector(float(np.median(radius)), shape)
        for flags in (base, base | cv2.CALIB_CB_CLUSTERING):
            g = _grid(img, spec, flags, det)
            if g is not None:
                j = np.argmin(np.linalg.norm(g[:, None] - p[None], axis=2), axis=1)
                if len(set(j.tolist())) == spec.n_points and np.all(np.linalg.norm(g - p[j], axis=1) < 1.0):
                    return p[j]
        if len(keep) == spec.n_points:
            return None
        keep = np.delete(keep, int(np.argmax(doubt_scores(p, s))))
    return None


def _uniform_detector(radius_px: float, shape: tuple[int, int]):
    """Blob detector for the synthetic image (black discs on white, radius about ``radius_px``)."""
    p = cv2.SimpleBlobDetector_Params()
    p.filterByColor, p.blobColor = True, 0
    p.minThreshold, p.maxThreshold, p.thresholdStep = 100, 160, 30
    p.minRepeatability = 1
    p.filterByArea = True
    p.minArea = max(2.0, 0.1 * np.pi * radius_px ** 2)
    p.maxArea = float(shape[0] * shape[1])
    p.filterByCircularity = p.filterByConvexity = p.filterByInertia = False
    p.minDistBetweenBlobs = 1.0
    return cv2.SimpleBlobDetector_create(p)


def refine_centres(grey: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Re-measure each dot's centre as its darkness-weighted centroid (px, (N, 2)).

    Per dot: a window of ~0.9 x the distance to its nearest neighbour; the dot is the connected
    region darker than the mid-level between the dot's inside (median of the region eroded by
    2 px) and the paper around it (median of a 3-6 px ring outside it); the centre is the
    centroid of ``clip((paper - I) / (paper - dot), 0, 1)`` over the region grown by 3 px. A
    point-symmetric blur keeps that centroid at the dot image's area centroid (what
    ``core.calib.circle_bias`` models), and unlike the blob detector's multi-threshold contours
    it cannot be pulled by noise at thresholds near the paper level (seen: 5-7 px on clean
    tilted views). Dots whose region is not clean (touches the window, too small, no contrast)
    keep their input position.

    Returns (centres (N, 2), refined (N,) bool).
    """
    g = np.asarray(grey)
    pts = np.asarray(pts, float)
    h, w = g.shape[:2]
    out = pts.copy()
    ok = np.zeros(len(pts), bool)
    if len(pts) < 2:
        return out, ok
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(len(pts)) * 1e12
    nn = d.min(axis=1)
    k3 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))
    k6 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (13, 13))
    k2 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    for i, (p, r) in enumerate(zip(pts, nn)):
        half = int(max(6, round(0.9 * r)))
        x0, y0 = max(0, int(round(p[0])) - half), max(0, int(round(p[1])) - half)
        x1, y1 = min(w, int(round(p[0])) + half + 1), min(h, int(round(p[1])) + half + 1)
        if x1 - x0 < 5 or y1 - y0 < 5 or not (x0 <= p[0] < x1 and y0 <= p[1] < y1):
            continue
        win = g[y0:y1, x0:x1].astype(np.float32)
        lo0, hi0 = np.percentile(win[::3, ::3], (2, 90))     # a coarse threshold is enough here
        if hi0 - lo0 < 10 * (1 if g.dtype == np.uint8 else 256):
            continue
        n, lab = cv2.connectedComponents((win < 0.5 * (lo0 + hi0)).astype(np.uint8), connectivity=8)
        cx, cy = int(round(p[0])) - x0, int(round(p[1])) - y0
        k = lab[cy, cx]
        if k == 0:
            continue
        mask = (lab == k).astype(np.uint8)
        if mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any() or mask.sum() < 9:
            continue
        inner = cv2.erode(mask, k2).astype(bool)
        grow = cv2.dilate(mask, k3)
        ring = cv2.dilate(mask, k6).astype(bool) & ~grow.astype(bool)
        if inner.sum() < 3 or ring.sum() < 8:
            continue
        if grow[0].any() or grow[-1].any() or grow[:, 0].any() or grow[:, -1].any():
            continue
        # Paper brightness as a plane fitted to the ring (uneven light), then darkness as the
        # fraction of it the dot absorbs (the dot's albedo ratio is the same everywhere).
        ry, rx = np.nonzero(ring)
        A = np.column_stack([np.ones(len(rx)), rx, ry])
        coef, *_ = np.linalg.lstsq(A, win[ry, rx].astype(np.float64), rcond=None)
        gy, gx = np.nonzero(grow)
        paper = coef[0] + coef[1] * gx + coef[2] * gy
        if not np.all(paper > 0):
            continue
        ratio = win[gy, gx] / paper
        iy, ix = np.nonzero(inner)
        rho = float(np.median(win[iy, ix] / (coef[0] + coef[1] * ix + coef[2] * iy)))
        if not rho < 0.9:
            continue
        wgt = np.clip((1.0 - ratio) / (1.0 - rho), 0.0, 1.0)
        s = float(wgt.sum())
        if s <= 0:
            continue
        c = np.array([(wgt * gx).sum() / s + x0, (wgt * gy).sum() / s + y0])
        if np.linalg.norm(c - p) < 0.3 * r:
            out[i], ok[i] = c, True
    return out, ok


def find_circle_grid(grey: np.ndarray, spec: TargetSpec, fast: bool = False,
                     refine: bool = True) -> np.ndarray | None:
    """Circle centres (N, 2) px of ``spec`` (a "circles" or "acircles" grid) in ``grey`` (uint8),
    in ``spec.object_points()`` order (see the module docstring), or None when not found.

    ``fast``: live preview: only the first (cheap) search, no refinement.
    ``refine``: re-measure the centres with ``refine_centres`` (darkness-weighted centroids;
    on the simulator 0.008-0.018 px rms against 0.026-0.06 px for the blob detector's, and
    no 1-7 px outliers); False returns the blob detector's centres as ``_detect_circles`` does.
    """
    from core.calib.detect import blob_detector_for  # the detector the rest of the pipeline uses

    h, w = grey.shape[:2]
    base = _flags(spec)
    detector = blob_detector_for((w, h), spec)
    g = _grid(grey, spec, base, detector)
    if g is None and not fast:
        g = _grid(grey, spec, base | cv2.CALIB_CB_CLUSTERING, detector)
        if g is None:
            g = _grid(grey, spec, base)
        if g is None:
            g = _grid(grey, spec, base | cv2.CALIB_CB_CLUSTERING)
        if g is None:
            kps = detector.detect(grey)
            if len(kps) >= spec.n_points:
                xy = np.array([k.pt for k in kps], np.float64)
                size = np.array([k.size for k in kps], np.float64)
                g = _grid_from_candidates((h, w), xy, size, spec)
    if g is None:
        return None
    if refine and not fast:
        g, _ok = refine_centres(grey, g)
    return order_like_detect(g, spec)
