"""Sub-pixel refinement of chessboard (and ChArUco) corners by point symmetry.

Why: ``cv2.cornerSubPix`` samples its window by bilinear interpolation on the pixel grid; on
blurred, area-sampled corners its error depends on where the corner falls inside the pixel
("pixel locking"). On this project's renderer it leaves 0.034 px rms on noise-free images (0.02
px even on an ideal synthetic X-junction), which is what limited the principal point of the
25 mm lens to 0.5-1 px (``bench camera``).

Method: an X-junction (two straight edges crossing) blurred by any point-symmetric blur and
sampled by square pixels is point-symmetric about its centre c: I(c + d) = I(c - d). Lines
stay lines under perspective, so this holds for tilted boards too, as long as the window stays
clear of the neighbouring corners. The refiner minimises over c

    sum_d  w(d) * (I(c + d) - I(c - d) - 2 g.d)^2

over a disc of offsets d (one of each +-d pair, Gaussian weights w of sigma half/2), where g
absorbs a linear illumination gradient across the window (an additive ramp is antisymmetric
and would otherwise pull c along it). I is evaluated off the pixel grid with cubic B-spline
interpolation of a local patch around each corner (prefiltered with an 8 px margin, so the
patch edge does not reach the window), which is accurate to ~1e-3 of the contrast on edges
blurred by >= 0.5 px and has no pixel-locking of its own. The residual is solved by
Gauss-Newton with the Jacobian taken once at the start (chord method, Jacobian 2 grad I(c + d)
from a Sobel of the patch); it starts from the cornerSubPix result, so 2-3 iterations reach 5e-4 px.

Result on the simulator (``bench camera``; 12x9 board, 25 mm lens, blur 0.7 px): 0.0067 px rms
noise-free (cornerSubPix 0.034 px), 0.009 px at 1 DN and 0.013 px at 3 DN read noise; the
calibration RMS falls from 0.035-0.041 px to 0.008-0.014 px, the principal-point error from
0.5-1.1 px to 0.07-0.34 px.

Coordinates are image px with the origin at the centre of the top-left pixel (OpenCV's
convention, as in ``core.calib.detect``).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

#: Pixels of spline-prefilter margin around each window (mirror-boundary error decays as 0.27^k).
_PREFILTER_MARGIN_PX = 8


def _bspline3_weights(t: np.ndarray) -> np.ndarray:
    """(N, 4) cubic B-spline weights of the samples at -1, 0, 1, 2 for positions t in [0, 1)."""
    t = np.asarray(t, np.float64)
    t2, t3 = t * t, t * t * t
    return np.stack([(1 - t) ** 3, 3 * t3 - 6 * t2 + 4, -3 * t3 + 3 * t2 + 3 * t + 1, t3], axis=1) / 6.0


def symmetric_offsets(half_px: int) -> tuple[np.ndarray, np.ndarray]:
    """One offset of each +-d pair inside the disc of radius ``half_px`` (px), and its weight.

    Returns (d (M, 2) px, w (M,)): d has dy > 0 or (dy == 0 and dx > 0); w is a Gaussian of
    sigma half_px / 2.
    """
    r = np.arange(-half_px, half_px + 1, dtype=np.float64)
    dx, dy = np.meshgrid(r, r)
    keep = ((dy > 0) | ((dy == 0) & (dx > 0))) & (dx ** 2 + dy ** 2 <= half_px ** 2)
    d = np.column_stack([dx[keep], dy[keep]])
    w = np.exp(-(d ** 2).sum(axis=1) / (2.0 * (0.5 * half_px) ** 2))
    return d, w


@dataclass
class SymmetricRefinement:
    """Result of ``refine_symmetric_detailed`` for N corners.

    Attributes:
        points_px: (N, 2) refined corners (u, v) px; the start where ``ok`` is False.
        ok: (N,) the corner was refined.
        inside: (N,) the window (plus the prefilter margin) lay inside the image; where it did
            not, nothing was tried (``ok`` False).
        asymmetry: (N,) what the point-symmetric model leaves unexplained: weighted rms of
            I(c + d) - I(c - d) - 2 g.d at the result, divided by the window's contrast (weighted
            rms of |I(c + d) + I(c - d) - 2 mean|). ~0.01-0.03 on clean corners (noise), 0.1-0.5
            where a laser line, a glint or dirt lies off-centre in the window. NaN where not
            refined.
        peak_asymmetry: (N,) the largest |unexplained| in the window, divided by the same
            contrast: a thin bright line (laser stripe, glint) off the corner's centre shows here
            even when it covers few pixels. NaN where not refined.
    """

    points_px: np.ndarray
    ok: np.ndarray
    inside: np.ndarray
    asymmetry: np.ndarray
    peak_asymmetry: np.ndarray


def refine_symmetric(
    grey: np.ndarray,
    points_px: np.ndarray,
    half_px: int,
    max_iter: int = 6,
    tol_px: float = 5e-4,
    max_shift_px: float = 0.5,
) -> tuple[np.ndarray, np.ndarray]:
    """Refine X-junction corners by point symmetry: ``(refined (N, 2) px, ok (N,))``.

    See ``refine_symmetric_detailed`` for the arguments and for the per-corner evidence."""
    r = refine_symmetric_detailed(grey, points_px, half_px, max_iter, tol_px, max_shift_px)
    return r.points_px, r.ok


def refine_symmetric_detailed(
    grey: np.ndarray,
    points_px: np.ndarray,
    half_px: int,
    max_iter: int = 6,
    tol_px: float = 5e-4,
    max_shift_px: float = 0.5,
) -> tuple[np.ndarray, np.ndarray]:
    """Refine X-junction corners by point symmetry (see the module docstring).

    Args:
        grey: single-channel image (any dtype; used as float).
        points_px: (N, 2) starting corners (u, v) px, e.g. from ``cv2.cornerSubPix``; they
            must be within ~0.5 px of the true corner.
        half_px: window radius (px, >= 2); keep it below ~0.35 of the corner spacing so that
            no neighbouring corner enters the window.
        max_iter, tol_px: Gauss-Newton iterations / stop when every step is below tol_px; a
            corner whose last step is still above 20 x tol_px keeps its start.
        max_shift_px: a corner that moves farther than this from its start (a window caught
            on something that is not an X-junction) keeps its start.

    Returns:
        ``SymmetricRefinement``. ``ok`` is False where the start was kept: window (plus
        margin) not inside the image, flat or degenerate window, no convergence, or a move
        beyond ``max_shift_px``.
    """
    pts = np.asarray(points_px, np.float64).reshape(-1, 2)
    out = pts.copy()
    ok = np.zeros(len(pts), bool)
    inside_all = np.zeros(len(pts), bool)
    asym = np.full(len(pts), np.nan)
    half_px = int(half_px)
    if len(pts) == 0 or half_px < 2:
        return SymmetricRefinement(out, ok, inside_all, asym, asym.copy())
    img = np.asarray(grey)
    if img.ndim != 2:
        raise ValueError("refine_symmetric needs a single-channel image")
    h, w = img.shape
    reach = half_px + int(np.ceil(max_shift_px)) + 3
    side = 2 * (reach + _PREFILTER_MARGIN_PX) + 1
    finite = np.isfinite(pts).all(axis=1)
    origin = np.round(np.where(finite[:, None], pts, -1e6)).astype(np.int64) - (reach + _PREFILTER_MARGIN_PX)
    inside = (finite & (origin[:, 0] >= 0) & (origin[:, 1] >= 0)
              & (origin[:, 0] + side <= w) & (origin[:, 1] + side <= h))
    inside_all = inside.copy()
    idx = np.nonzero(inside)[0]
    if idx.size == 0:
        return SymmetricRefinement(out, ok, inside_all, asym, asym.copy())
    c0 = pts[idx]
    org = origin[idx]
    n = len(idx)

    # Local patches around each corner, and their cubic B-spline coefficients.
    ar = np.arange(side)
    patches = img[(org[:, 1, None] + ar)[:, :, None], (org[:, 0, None] + ar)[:, None, :]].astype(np.float64)
    coef = ndimage.spline_filter1d(patches, 3, axis=1, mode="mirror")
    coef = ndimage.spline_filter1d(coef, 3, axis=2, mode="mirror")
    row0 = (np.arange(n) * side)[:, None].astype(np.float64)
    # Only the coefficients the window can reach (the margin was needed for the prefilter only).
    core = np.ascontiguousarray(coef[:, _PREFILTER_MARGIN_PX:side - _PREFILTER_MARGIN_PX,
                                     _PREFILTER_MARGIN_PX:side - _PREFILTER_MARGIN_PX])
    cs = core.shape[1]

    d, wt = symmetric_offsets(half_px)
    m = len(d)

    di = d.astype(np.int64)
    nn = np.arange(n)[:, None]

    def samples(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(I(c + d), I(c - d)) for every corner and offset, each (n, m).

        d is integer, so c + d and c - d share the sub-pixel phase t of c: both come from one
        copy of the patch shifted by t (separable 4-tap B-spline weights), read at integer
        indices."""
        q = c - org - _PREFILTER_MARGIN_PX  # local position in the cropped coefficients (px)
        i0 = np.floor(q).astype(np.int64)
        t = q - i0
        wx, wy = _bspline3_weights(t[:, 0]), _bspline3_weights(t[:, 1])
        # shifted[:, b, a] = I(local y = b + 1 + t_y, local x = a + 1 + t_x)
        sx = sum(wx[:, k, None, None] * core[:, :, k:cs - 3 + k] for k in range(4))
        shifted = sum(wy[:, k, None, None] * sx[:, k:cs - 3 + k, :] for k in range(4))
        by, bx = (i0[:, 1] - 1)[:, None], (i0[:, 0] - 1)[:, None]
        plus = shifted[nn, by + di[None, :, 1], bx + di[None, :, 0]]
        minus = shifted[nn, by - di[None, :, 1], bx - di[None, :, 0]]
        return plus, minus

    def residual(c: np.ndarray) -> np.ndarray:
        """I(c + d) - I(c - d), (n, m)."""
        plus, minus = samples(c)
        return plus - minus

    # Jacobian w.r.t. c, once (chord method): for a symmetric I, grad I(c - d) = -grad I(c + d),
    # so d r / d c = 2 grad I(c + d), with the gradient from a 3x3 Sobel of the patches (its
    # smoothing weights the edges' flanks over the exact centre line, which on the simulator
    # leaves a lower error than the exact spline derivative: 0.007 vs 0.011 px noise-free).
    tall_img = patches.reshape(n * side, side)
    gx = cv2.Sobel(tall_img, cv2.CV_64F, 1, 0, ksize=3, scale=0.125)
    gy = cv2.Sobel(tall_img, cv2.CV_64F, 0, 1, ksize=3, scale=0.125)
    q = c0[:, None, :] + d[None] - org[:, None, :]
    rows, cols = (q[..., 1] + row0).ravel(), q[..., 0].ravel()
    jx = 2.0 * ndimage.map_coordinates(gx, [rows, cols], order=1, mode="nearest").reshape(n, m)
    jy = 2.0 * ndimage.map_coordinates(gy, [rows, cols], order=1, mode="nearest").reshape(n, m)
    J = np.empty((n, m, 4))
    J[..., 0], J[..., 1] = jx, jy
    J[..., 2] = -2.0 * d[None, :, 0]
    J[..., 3] = -2.0 * d[None, :, 1]
    JtW = np.transpose(J * wt[None, :, None], (0, 2, 1))       # (n, 4, m)
    A = JtW @ J                                                  # (n, 4, 4)
    scale = np.trace(A, axis1=1, axis2=2)[:, None, None]
    A_reg = A + 1e-12 * scale * np.eye(4)
    contrast = np.abs(jx).mean(axis=1) + np.abs(jy).mean(axis=1)
    good = np.isfinite(A).all(axis=(1, 2)) & (contrast > 1e-6)
    cond = np.full(n, np.inf)
    if good.any():
        cond[good] = np.linalg.cond(A_reg[good])
    good &= cond < 1e10
    solver = np.zeros((n, 4, m))
    if good.any():
        solver[good] = np.linalg.solve(A_reg[good], JtW[good])  # (n, 4, m)

    c = c0.copy()
    last = np.full(n, np.inf)
    pinned = np.zeros(n, bool)
    for _ in range(max_iter):
        r = residual(c)
        step = -np.einsum("nkm,nm->nk", solver[:, :2, :], r)
        step = np.clip(step, -0.5, 0.5)
        step[~good] = 0.0
        c += step
        # Stay where the patch reaches; a corner pinned at the bound is not accepted below.
        pinned |= (np.abs(c - c0) > max_shift_px).any(axis=1)
        c = np.clip(c, c0 - max_shift_px, c0 + max_shift_px)
        last = np.abs(step).max(axis=1)
        if (last[good] < tol_px).all():
            break
    moved = np.linalg.norm(c - c0, axis=1)
    # Accept a corner whose last step is small against the result's own accuracy (~0.01 px).
    accept = good & ~pinned & (last < 20 * tol_px) & np.isfinite(c).all(axis=1) & (moved <= max_shift_px)
    out[idx[accept]] = c[accept]
    ok[idx[accept]] = True

    # Evidence: how much of the window the symmetric model (with its light ramp) leaves unexplained.
    plus, minus = samples(c)
    r = plus - minus
    p = np.einsum("nkm,nm->nk", solver, r)                       # remaining step and the ramp g
    unexplained = r + p[:, 0, None] * jx + p[:, 1, None] * jy - 2.0 * (p[:, 2, None] * d[None, :, 0]
                                                                     + p[:, 3, None] * d[None, :, 1])
    wsum = wt.sum()
    mean = (wt[None] * (plus + minus)).sum(axis=1, keepdims=True) / (2 * wsum)
    contrast = np.sqrt((wt[None] * (0.5 * (plus + minus) - mean) ** 2).sum(axis=1) / wsum)
    resid = np.sqrt((wt[None] * unexplained ** 2).sum(axis=1) / wsum)
    peak = np.abs(unexplained).max(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        score = np.where(good & (contrast > 0), resid / contrast, np.nan)
        peak_score = np.where(good & (contrast > 0), peak / contrast, np.nan)
    asym[idx[accept]] = score[accept]
    peak_all = np.full(len(pts), np.nan)
    peak_all[idx[accept]] = peak_score[accept]
    return SymmetricRefinement(out, ok, inside_all, asym, peak_all)
