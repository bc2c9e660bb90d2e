"""Guided refinement and densification of the matches (Weldscope's addition to paper 002).

The descriptor matches that survive the improved RANSAC are accurate but sparse (the paper's
~800 inliers per pair are ~12-17 % of its features) and each keypoint was located
independently in the two images, so a pair carries both detectors' localisation errors. This
stage uses the inliers as seeds:

1. the parallax field p(u, v) = (right point in the pre-warped frame) - (left point) of the
   seeds is interpolated over the left image by 2-D local linear regression (the LOWESS of
   ``core.stereo.surface`` in image coordinates); p is smooth because it is the height of the
   surface times the rig's sensitivity;
2. candidates: corners of the left image (``cv2.goodFeaturesToTrack`` in the feature mask)
   plus the seeds themselves, kept where the field is supported by seeds;
3. each candidate is tracked from the left image into the pre-warped right image by pyramidal
   Lucas-Kanade (``cv2.calcOpticalFlowPyrLK``) started at its predicted position, then tracked
   back; pairs whose forward-backward error exceeds ``fb_max_px`` are dropped. Both images are
   band-passed first (I - Gaussian(I, ``highpass_sigma_px``)): the arc's glare halo and the
   specular highlights add smooth, view-dependent brightness that would pull the tracker (and
   with it the height) while the texture itself is the same in both views;
4. the pipeline then checks every pair against the RANSAC model (epipolar distance) and the
   calibration (triangulation residual, height range) exactly as it checks the inliers.

The result is a dense set of sub-pixel pairs in the same pre-warped frame.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from core.stereo.surface import Neighbourhoods, lowess_2d


@dataclass
class GuidedConfig:
    max_corners: int = 2500
    quality: float = 0.004
    min_distance_px: int = 4
    block_size: int = 5
    win_px: int = 11
    levels: int = 1
    fb_max_px: float = 0.25
    min_eig: float = 1e-3            #: LK's minimum eigenvalue of the gradient matrix (aperture problem)
    highpass_sigma_px: float = 3.0   #: > 0: track band-passed images (I - blur(I)), immune to smooth glare gradients
    field_window_px: float = 20.0
    field_min_points: int = 6
    field_max_gap_px: float = 45.0
    min_seeds: int = 8


@dataclass
class GuidedPairs:
    """uv_left (K, 2) px and uv_right_warped (K, 2) px (pre-warped right frame), is_seed (K,)."""

    uv_left: np.ndarray
    uv_right_warped: np.ndarray
    is_seed: np.ndarray
    fb_error_px: np.ndarray
    candidates: int


def guided_pairs(
    grey_left: np.ndarray,
    grey_right_warped: np.ndarray,
    seeds_left: np.ndarray,
    seeds_right_warped: np.ndarray,
    mask_left: np.ndarray | None = None,
    roi: tuple[int, int, int, int] | None = None,
    config: GuidedConfig | None = None,
) -> GuidedPairs:
    """Refine the seeds and add guided pairs (see the module docstring).

    Args:
        grey_left, grey_right_warped: HxW uint8 grey images (the right one pre-warped).
        seeds_left, seeds_right_warped: (S, 2) inlier pairs in those two frames (px).
        mask_left: HxW uint8, where candidates may be taken (e.g. the feature mask).
        roi: (x, y, w, h) region for the candidates.
    """
    cfg = config or GuidedConfig()
    sl = np.asarray(seeds_left, float).reshape(-1, 2)
    sr = np.asarray(seeds_right_warped, float).reshape(-1, 2)
    empty = GuidedPairs(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, bool), np.zeros(0), 0)
    if len(sl) < cfg.min_seeds:
        return empty
    h, w = grey_left.shape[:2]
    x0, y0, rw, rh = roi if roi is not None else (0, 0, w, h)
    m = np.zeros((h, w), np.uint8)
    m[y0:y0 + rh, x0:x0 + rw] = 255
    if mask_left is not None:
        m &= np.asarray(mask_left, np.uint8)
    # corners inside the candidate region only: the eigenvalue map is computed on that region
    # grown by a margin (the block and the Sobel aperture), which gives the same corners as the
    # whole image at a fraction of the cost
    cx0, cy0, cx1, cy1 = _grow((x0, y0, x0 + rw, y0 + rh), cfg.block_size + 3, w, h)
    corners = cv2.goodFeaturesToTrack(np.ascontiguousarray(grey_left[cy0:cy1, cx0:cx1]), cfg.max_corners,
                                      cfg.quality, cfg.min_distance_px, mask=np.ascontiguousarray(m[cy0:cy1, cx0:cx1]),
                                      blockSize=cfg.block_size)
    cand = corners.reshape(-1, 2).astype(float) + [cx0, cy0] if corners is not None else np.zeros((0, 2))
    pts = np.concatenate([sl, cand])
    is_seed = np.concatenate([np.ones(len(sl), bool), np.zeros(len(cand), bool)])
    par = sr - sl
    # both components of the field share the seeds' neighbourhoods: search them once
    nb = Neighbourhoods.build(cKDTree(sl), pts, max(cfg.field_min_points, 3), len(sl), cfg.field_window_px)
    px = lowess_2d(sl, par[:, 0], pts, cfg.field_window_px, cfg.field_min_points, max_gap_mm=cfg.field_max_gap_px,
                   nbrs=nb)
    py = lowess_2d(sl, par[:, 1], pts, cfg.field_window_px, cfg.field_min_points, max_gap_mm=cfg.field_max_gap_px,
                   nbrs=nb)
    ok = np.isfinite(px) & np.isfinite(py)
    pts, is_seed, pred = pts[ok], is_seed[ok], pts[ok] + np.column_stack([px[ok], py[ok]])
    if len(pts) == 0:
        return empty
    # band-pass and track on the part of both images around the points only (the right image
    # is pre-warped into the left frame): the margin keeps the filters' and the pyramid's
    # borders far from every window a kept track can reach (a track farther than 1.5 windows
    # from its prediction is rejected below)
    allp = np.concatenate([pts, pred])
    bx0, by0, bx1, by1 = _grow((int(np.floor(allp[:, 0].min())), int(np.floor(allp[:, 1].min())),
                                int(np.ceil(allp[:, 0].max())) + 1, int(np.ceil(allp[:, 1].max())) + 1),
                               _track_margin(cfg), w, h)
    a = 2 ** max(cfg.levels, 0)          # origin on the pyramid's grid: same coarse pixels as the whole image
    bx0, by0 = bx0 - bx0 % a, by0 - by0 % a
    gl = np.ascontiguousarray(grey_left[by0:by1, bx0:bx1])
    gr = np.ascontiguousarray(grey_right_warped[by0:by1, bx0:bx1])
    if cfg.highpass_sigma_px > 0:
        gl = _highpass(gl, cfg.highpass_sigma_px)
        gr = _highpass(gr, cfg.highpass_sigma_px)
    off = np.array([bx0, by0], float)
    p0 = (pts - off).astype(np.float32).reshape(-1, 1, 2)
    p1 = (pred - off).astype(np.float32).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.003)
    win = (cfg.win_px, cfg.win_px)
    fwd, st1, _ = cv2.calcOpticalFlowPyrLK(gl, gr, p0, p1.copy(), winSize=win,
                                           maxLevel=cfg.levels, criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
                                           minEigThreshold=cfg.min_eig)
    bwd, st2, _ = cv2.calcOpticalFlowPyrLK(gr, gl, fwd, p0.copy(), winSize=win,
                                           maxLevel=cfg.levels, criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
                                           minEigThreshold=cfg.min_eig)
    fb = np.linalg.norm(bwd.reshape(-1, 2) + off - pts, axis=1)
    good = (st1.ravel() == 1) & (st2.ravel() == 1) & (fb < cfg.fb_max_px)
    fr = fwd.reshape(-1, 2) + off
    good &= (fr[:, 0] >= 0) & (fr[:, 0] <= w - 1) & (fr[:, 1] >= 0) & (fr[:, 1] <= h - 1)
    # a track must stay near its prediction (the field is smooth; a jump is a wrong basin)
    good &= np.linalg.norm(fr - pred, axis=1) < 3.0 * cfg.win_px / 2
    return GuidedPairs(pts[good], fr[good], is_seed[good], fb[good], int(len(cand)))


def _grow(box: tuple[int, int, int, int], margin: int, w: int, h: int) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) grown by ``margin`` px and clipped to a w x h image."""
    x0, y0, x1, y1 = box
    return max(0, x0 - margin), max(0, y0 - margin), min(w, x1 + margin), min(h, y1 + margin)


def _track_margin(cfg: GuidedConfig) -> int:
    """Crop margin (px) for tracking: the high-pass kernel radius (4 sigma), the window at the
    coarsest pyramid level, the largest accepted jump (1.5 windows) and the pyramid's border."""
    return int(np.ceil(4 * max(cfg.highpass_sigma_px, 0) + (cfg.win_px + 2) * 2 ** cfg.levels
                       + 1.5 * cfg.win_px + 8 * 2 ** cfg.levels))


def _highpass(grey: np.ndarray, sigma: float) -> np.ndarray:
    """128 + (I - Gaussian(I)) as uint8: removes the smooth brightness of glare halos, keeps texture."""
    g = grey.astype(np.float32)
    hp = g - cv2.GaussianBlur(g, (0, 0), sigma)
    return np.clip(128.0 + 2.0 * hp, 0, 255).astype(np.uint8)
