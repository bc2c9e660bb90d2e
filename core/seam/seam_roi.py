"""Adaptive seam ROI (ROI2) from 128 x 64 sliding windows, HOG + LBP + linear SVM (paper 003, 5.1-5.2).

Windows are 64 px wide and 128 px tall (the seam runs down the image from the pool), on an
8 px grid over the seam search band. Each window is scored by two linear SVMs, one on its
HOG descriptor, one on its LBP descriptor; the windows are fused as in section 5.2:

1. the windows the HOG SVM accepts, and their centre c_H;
2. the windows the LBP SVM accepts, minus those farther than 100 px from c_H;
3. ROI2 = the mean position of the union (a 64 x 128 window).

HOG (Dalal-Triggs, as the paper's Fig. 13): [-1, 0, 1] gradients, unsigned orientation in 9
bins of 20 deg with linear interpolation between bin centres, 8 x 8 px cells, 2 x 2-cell
blocks at an 8 px stride, L2-Hys block normalisation (clip 0.2) -> 7 x 15 blocks x 36 = 3780
values per window. (No Gaussian block weighting or spatial interpolation, unlike OpenCV's.)

LBP: 8-neighbour code (bit k set when neighbour k >= centre; neighbours clockwise from the
top-left), window split into 32 x 32 cells (2 x 4), a 256-bin histogram per cell normalised by
the cell's pixel count -> 2048 values per window.

Both descriptors are computed once per frame for the whole band (blocks and codes are shared
by overlapping windows), and because the SVMs are linear the score of every window is a
correlation of the weight template with the band's feature maps: exactly the per-window
``w . x + b``, at a fraction of the cost. ``window_hog`` / ``window_lbp`` give the per-window
vectors for training; they use the same code, so training and detection agree bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

Rect = tuple[int, int, int, int]

WIN_W, WIN_H = 64, 128
CELL = 8
NBINS = 9
BLOCKS_X, BLOCKS_Y = WIN_W // CELL - 1, WIN_H // CELL - 1  # 7, 15
HOG_DIM = BLOCKS_X * BLOCKS_Y * 4 * NBINS  # 3780
LBP_CELL = 32
LBP_CX, LBP_CY = WIN_W // LBP_CELL, WIN_H // LBP_CELL  # 2, 4
LBP_DIM = LBP_CX * LBP_CY * 256  # 2048
STRIDE = CELL


def _crop_with_margin(gray: np.ndarray, rect: Rect, m: int = 1) -> np.ndarray:
    """float32 crop of ``rect`` plus ``m`` px of context (edge-replicated outside the image)."""
    x, y, w, h = rect
    H, W = gray.shape[:2]
    if x - m >= 0 and y - m >= 0 and x + w + m <= W and y + h + m <= H:  # the usual case: a plain slice
        return gray[y - m:y + h + m, x - m:x + w + m].astype(np.float32)
    ys = np.clip(np.arange(y - m, y + h + m), 0, H - 1)
    xs = np.clip(np.arange(x - m, x + w + m), 0, W - 1)
    return gray[np.ix_(ys, xs)].astype(np.float32)


#: bin index modulo NBINS for floor(t) + 1, t in [-0.5, 18): a table lookup is ~4x cheaper than %
_BIN_MOD = (np.arange(-1, 2 * NBINS + 2) % NBINS).astype(np.int32)


# ----------------------------------------------------------------------------- HOG
def hog_block_grid(gray: np.ndarray, rect: Rect) -> np.ndarray:
    """Normalised HOG blocks of a region: (h/8 - 1, w/8 - 1, 36) float32.

    ``rect`` = (x, y, w, h) with w, h multiples of 8; gradients use 1 px of context around it.
    """
    x, y, w, h = rect
    a = _crop_with_margin(gray, rect, 1)
    gx = a[1:-1, 2:] - a[1:-1, :-2]
    gy = a[2:, 1:-1] - a[:-2, 1:-1]
    mag, ang = cv2.cartToPolar(gx, gy, angleInDegrees=True)  # ang in [0, 360)
    # unsigned orientation: bin position t = ang * 9 / 180 - 0.5 taken modulo 9 (an angle of
    # a + 180 deg lands on the same bins as a)
    binf = ang * np.float32(NBINS / 180.0)
    binf -= np.float32(0.5)
    b0f = np.floor(binf)
    f1 = binf - b0f
    bi = b0f.astype(np.int32)
    bi += 1
    b0 = _BIN_MOD[bi]
    b1 = _BIN_MOD[bi + 1]
    ncy, ncx = h // CELL, w // CELL
    cell = _cell_index(h, w)
    n = ncy * ncx * NBINS
    w1 = mag * f1
    hist = np.bincount((cell + b0).ravel(), weights=(mag - w1).ravel(), minlength=n)
    hist += np.bincount((cell + b1).ravel(), weights=w1.ravel(), minlength=n)
    hist = hist.reshape(ncy, ncx, NBINS).astype(np.float32)
    blocks = np.concatenate([hist[:-1, :-1], hist[:-1, 1:], hist[1:, :-1], hist[1:, 1:]], axis=2)
    # L2-Hys
    eps = np.float32(1e-3)
    blocks = blocks / np.sqrt((blocks * blocks).sum(axis=2, keepdims=True) + eps * eps)
    np.minimum(blocks, np.float32(0.2), out=blocks)
    blocks = blocks / np.sqrt((blocks * blocks).sum(axis=2, keepdims=True) + eps * eps)
    return blocks


_CELL_IDX: dict = {}


def _cell_index(h: int, w: int) -> np.ndarray:
    """(h, w) int32: NBINS x the index of each pixel's 8 x 8 cell (cached per size)."""
    key = (h, w)
    if key not in _CELL_IDX:
        cy = (np.arange(h) // CELL)[:, None]
        cx = (np.arange(w) // CELL)[None, :]
        _CELL_IDX[key] = ((cy * (w // CELL) + cx) * NBINS).astype(np.int32)
        if len(_CELL_IDX) > 16:
            _CELL_IDX.pop(next(iter(_CELL_IDX)))
    return _CELL_IDX[key]


def window_hog(gray: np.ndarray, x: int, y: int) -> np.ndarray:
    """HOG descriptor (3780,) of the 64 x 128 window with top-left (x, y)."""
    return hog_block_grid(gray, (x, y, WIN_W, WIN_H)).reshape(-1)


def hog_score_map(blocks: np.ndarray, w: np.ndarray, b: float) -> np.ndarray:
    """Linear-SVM score of every window on the block grid: (nby - 14, nbx - 6).

    ``w`` is the 3780-vector in ``window_hog`` order (block row, block column, 36).
    """
    nby, nbx, _ = blocks.shape
    ny, nx = nby - BLOCKS_Y + 1, nbx - BLOCKS_X + 1
    if ny <= 0 or nx <= 0:
        return np.zeros((0, 0), np.float32)
    W = np.asarray(w, np.float32).reshape(BLOCKS_Y * BLOCKS_X, 36)
    # cv2.gemm, not numpy @: OpenBLAS threading costs more than it saves at this size
    P = cv2.gemm(np.ascontiguousarray(blocks.reshape(-1, 36)), W, 1.0, None, 0.0, flags=cv2.GEMM_2_T)
    P = P.reshape(nby, nbx, BLOCKS_Y, BLOCKS_X)
    out = np.full((ny, nx), np.float32(b), np.float32)
    for a in range(BLOCKS_Y):
        for c in range(BLOCKS_X):
            out += P[a:a + ny, c:c + nx, a, c]
    return out


# ----------------------------------------------------------------------------- LBP
_NEIGH = [(-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1)]


def lbp_codes(gray: np.ndarray, rect: Rect) -> np.ndarray:
    """8-neighbour LBP codes (h, w) uint8 of a region (1 px of context around it)."""
    x, y, w, h = rect
    a = _crop_with_margin(gray, rect, 1)
    c = a[1:-1, 1:-1]
    code = np.zeros((h, w), np.uint8)
    for k, (dy, dx) in enumerate(_NEIGH):
        nb = a[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
        code |= ((nb >= c).astype(np.uint8) << np.uint8(k))
    return code


def window_lbp(gray: np.ndarray, x: int, y: int) -> np.ndarray:
    """LBP descriptor (2048,) of the 64 x 128 window with top-left (x, y): 2 x 4 cells of 32 px,
    256-bin histograms normalised by the cell's pixel count, cell order (row, column)."""
    codes = lbp_codes(gray, (x, y, WIN_W, WIN_H))
    out = np.empty((LBP_CY, LBP_CX, 256), np.float32)
    for r in range(LBP_CY):
        for c in range(LBP_CX):
            cell = codes[r * LBP_CELL:(r + 1) * LBP_CELL, c * LBP_CELL:(c + 1) * LBP_CELL]
            out[r, c] = np.bincount(cell.ravel(), minlength=256) / float(LBP_CELL * LBP_CELL)
    return out.reshape(-1)


def lbp_score_map(codes: np.ndarray, w: np.ndarray, b: float) -> np.ndarray:
    """Linear-SVM score of every window at an 8 px stride over a code map: (ny, nx).

    Uses sum_cells sum_px w_cell[code(px)] / 1024 = w . histograms, with 8 x 8 sub-cell sums.
    """
    h, wd = codes.shape
    ny, nx = (h - WIN_H) // STRIDE + 1, (wd - WIN_W) // STRIDE + 1
    if ny <= 0 or nx <= 0:
        return np.zeros((0, 0), np.float32)
    Wc = np.asarray(w, np.float32).reshape(LBP_CY * LBP_CX, 256).T / np.float32(LBP_CELL * LBP_CELL)  # (256, 8)
    sy, sx = h // STRIDE, wd // STRIDE
    hs, ws = sy * STRIDE, sx * STRIDE
    sub_id = _cell_index(hs, ws) // NBINS  # 8 x 8 sub-cell index of each pixel (STRIDE == CELL)
    hist = np.bincount((sub_id * 256 + codes[:hs, :ws]).ravel(), minlength=sy * sx * 256)
    sub = cv2.gemm(hist.reshape(sy * sx, 256).astype(np.float32), np.ascontiguousarray(Wc), 1.0, None, 0.0)
    sub = sub.reshape(sy, sx, -1)  # (sy, sx, 8)
    k = LBP_CELL // STRIDE  # 4 sub-cells per cell side
    # box sums of k x k sub-cells via a 2-D cumulative sum
    cs = np.zeros((sub.shape[0] + 1, sub.shape[1] + 1, sub.shape[2]), np.float32)
    cs[1:, 1:] = sub.cumsum(0).cumsum(1)
    box = cs[k:, k:] - cs[:-k, k:] - cs[k:, :-k] + cs[:-k, :-k]  # (sy-k+1, sx-k+1, 8)
    out = np.full((ny, nx), np.float32(b), np.float32)
    for r in range(LBP_CY):
        for c in range(LBP_CX):
            j = r * LBP_CX + c
            out += box[r * k:r * k + ny, c * k:c * k + nx, j]
    return out


# ----------------------------------------------------------------------------- ROI2
@dataclass
class SeamRoiResult:
    """ROI2 of one frame, with the windows behind it (full-image px)."""

    ok: bool
    roi: Rect | None = None                    #: (x, y, 64, 128)
    hog_windows: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  #: top-left (x, y) of HOG-accepted windows
    lbp_windows: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  #: LBP-accepted windows kept by the fusion
    lbp_dropped: int = 0                       #: LBP windows dropped (> max_dist from the HOG centre)
    max_hog_score: float = float("-inf")
    max_lbp_score: float = float("-inf")
    reason: str = ""


def band_rect(search: Rect, shape: tuple[int, ...]) -> Rect:
    """The search band clipped to the image and trimmed to multiples of 8 px (>= one window)."""
    x, y, w, h = (int(v) for v in search)
    H, W = shape[:2]
    x, y = max(0, x), max(0, y)
    w, h = min(w, W - x), min(h, H - y)
    w, h = (w // STRIDE) * STRIDE, (h // STRIDE) * STRIDE
    return (x, y, max(w, 0), max(h, 0))


def score_windows(gray: np.ndarray, search: Rect, model) -> tuple[Rect, np.ndarray, np.ndarray]:
    """HOG and LBP score maps of every 8 px-grid window in the search band.

    Returns (band rect, hog_scores (ny, nx), lbp_scores (ny, nx)); window (j, i) has its
    top-left at (band_x + 8 i, band_y + 8 j).
    """
    band = band_rect(search, gray.shape)
    if band[2] < WIN_W or band[3] < WIN_H:
        return band, np.zeros((0, 0), np.float32), np.zeros((0, 0), np.float32)
    hs = hog_score_map(hog_block_grid(gray, band), model.hog_w, model.hog_b)
    ls = lbp_score_map(lbp_codes(gray, band), model.lbp_w, model.lbp_b)
    ny, nx = min(hs.shape[0], ls.shape[0]), min(hs.shape[1], ls.shape[1])
    return band, hs[:ny, :nx], ls[:ny, :nx]


def fuse_windows(band: Rect, hog_scores: np.ndarray, lbp_scores: np.ndarray, max_dist_px: float = 100.0,
                 hog_threshold: float = 0.0, lbp_threshold: float = 0.0) -> SeamRoiResult:
    """HOG + LBP fusion of section 5.2 (see the module docstring)."""
    if hog_scores.size == 0:
        return SeamRoiResult(False, reason="the seam search band is smaller than one window")
    bx, by = band[0], band[1]
    jh, ih = np.nonzero(hog_scores > hog_threshold)
    mh = float(hog_scores.max())
    ml = float(lbp_scores.max()) if lbp_scores.size else float("-inf")
    if len(jh) == 0:
        return SeamRoiResult(False, max_hog_score=mh, max_lbp_score=ml, reason="no window classified as seam")
    hw = np.column_stack([bx + STRIDE * ih, by + STRIDE * jh]).astype(np.float64)
    centre = hw.mean(axis=0) + np.array([WIN_W / 2, WIN_H / 2])
    jl, il = np.nonzero(lbp_scores > lbp_threshold)
    lw = np.column_stack([bx + STRIDE * il, by + STRIDE * jl]).astype(np.float64)
    if len(lw):
        d = np.linalg.norm(lw + np.array([WIN_W / 2, WIN_H / 2]) - centre, axis=1)
        keep = d <= max_dist_px
        dropped = int((~keep).sum())
        lw = lw[keep]
    else:
        dropped = 0
    allw = np.vstack([hw, lw]) if len(lw) else hw
    x, y = allw.mean(axis=0)
    roi = (int(round(x)), int(round(y)), WIN_W, WIN_H)
    return SeamRoiResult(True, roi, hw, lw, dropped, mh, ml)


def seam_roi(gray: np.ndarray, search: Rect, model, max_dist_px: float = 100.0) -> tuple[SeamRoiResult, tuple]:
    """ROI2 of a denoised grey image: score the windows of ``search`` and fuse.

    The LBP SVM only scores the windows the fusion can keep: those whose centre lies within
    ``max_dist_px`` (per axis, then by distance in ``fuse_windows``) of the HOG windows' centre,
    and none at all when HOG found nothing - the result is the same as scoring every window.

    Returns (result, (band, hog_scores, lbp_scores)) - the maps are kept for display
    (LBP scores outside the scored region are -inf).
    """
    band = band_rect(search, gray.shape)
    empty = np.zeros((0, 0), np.float32)
    if band[2] < WIN_W or band[3] < WIN_H:
        return fuse_windows(band, empty, empty), (band, empty, empty)
    hs = hog_score_map(hog_block_grid(gray, band), model.hog_w, model.hog_b)
    ls = np.full(hs.shape, -np.inf, np.float32)
    jh, ih = np.nonzero(hs > model.hog_threshold)
    if len(jh):
        cx = band[0] + STRIDE * ih.mean() + WIN_W / 2
        cy = band[1] + STRIDE * jh.mean() + WIN_H / 2
        i0 = max(0, int(np.floor((cx - max_dist_px - WIN_W / 2 - band[0]) / STRIDE)))
        i1 = min(hs.shape[1] - 1, int(np.ceil((cx + max_dist_px - WIN_W / 2 - band[0]) / STRIDE)))
        j0 = max(0, int(np.floor((cy - max_dist_px - WIN_H / 2 - band[1]) / STRIDE)))
        j1 = min(hs.shape[0] - 1, int(np.ceil((cy + max_dist_px - WIN_H / 2 - band[1]) / STRIDE)))
        sub = (band[0] + STRIDE * i0, band[1] + STRIDE * j0,
               STRIDE * (i1 - i0) + WIN_W, STRIDE * (j1 - j0) + WIN_H)
        part = lbp_score_map(lbp_codes(gray, sub), model.lbp_w, model.lbp_b)
        ls[j0:j0 + part.shape[0], i0:i0 + part.shape[1]] = part
    return fuse_windows(band, hs, ls, max_dist_px, model.hog_threshold, model.lbp_threshold), (band, hs, ls)
