"""SURF fast-Hessian keypoint detector (paper 002 section 5.1, Bay et al. 2008), vectorised.

OpenCV 5 ships no SURF, so the detector is written here, following the box layout of
OpenSURF's ``ResponseLayer``:

* an integral image of the grey image scaled to [0, 1] (float64, so large sums stay exact);
* for a filter of size L (lobe l = L / 3, border b = (L - 1) / 2) the box approximations of
  the Gaussian second derivatives, normalised by the filter area L^2::

      Dxx = box(rows r-l+1 .. r+l-1, cols c-b .. c+b) - 3 * box(rows r-l+1 .. r+l-1, cols c-l//2 .. c+l//2)
      Dyy = the same transposed
      Dxy = box(TL) + box(BR) - box(TR) - box(BL)   (four l x l boxes around the centre)

* the response det(H) = Dxx * Dyy - (0.9 * Dxy)^2 (Eq. 9) for filter sizes 9, 15, 21, 27 in
  the first octave, the step between sizes doubling every octave (15, 27, 39, 51; 27, 51, 75,
  99; ...), sampled every ``init_step * 2**octave`` px;
* 3 x 3 x 3 non-maximum suppression on the two inner layers of each octave, with the
  threshold test first (the paper: "the maxima less than the threshold were excluded");
* one Newton step on the 3 x 3 x 3 neighbourhood for sub-pixel position and scale; points
  whose offset exceeds half a sample in any direction are dropped (as OpenSURF does).

Keypoint scale: sigma = 1.2 * L / 9 (the 9 x 9 filter approximates a Gaussian of sigma 1.2).
Image coordinates (u, v) = (column, row) in px, origin at the centre of the top-left pixel.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

#: Filter sizes of the first octave; later octaves double the step between sizes.
FIRST_OCTAVE_SIZES = (9, 15, 21, 27)


@dataclass
class HessianKeypoints:
    """Fast-Hessian keypoints of one image.

    Attributes:
        uv_px: (N, 2) sub-pixel positions (u = column, v = row), px.
        sigma_px: (N,) scale sigma = 1.2 * L / 9, px.
        response: (N,) det(H) at the maximum (area-normalised, image scaled to [0, 1]).
        laplacian: (N,) sign of the trace Dxx + Dyy (+1 dark blob on bright, -1 bright blob).
        octave: (N,) octave index.
    """

    uv_px: np.ndarray
    sigma_px: np.ndarray
    response: np.ndarray
    laplacian: np.ndarray
    octave: np.ndarray

    def __len__(self) -> int:
        return int(len(self.uv_px))

    def to_cv(self, class_id: int = 0) -> list[cv2.KeyPoint]:
        """OpenCV keypoints; ``size`` is the filter size L = 9 * sigma / 1.2 px."""
        return [
            cv2.KeyPoint(float(u), float(v), float(s * 9.0 / 1.2), -1.0, float(r), int(o), class_id)
            for (u, v), s, r, o in zip(self.uv_px, self.sigma_px, self.response, self.octave)
        ]


def octave_sizes(octave: int) -> tuple[int, int, int, int]:
    """The four filter sizes of ``octave`` (0-based): 9/15/21/27, 15/27/39/51, 27/51/75/99, ..."""
    step = 6 * 2**octave
    first = 9 if octave == 0 else 3 + 6 * 2**octave
    return tuple(first + i * step for i in range(4))  # type: ignore[return-value]


def integral_image(grey: np.ndarray) -> np.ndarray:
    """(H+1, W+1) float64 integral image of a grey image scaled to [0, 1] (uint8/uint16/float)."""
    g = np.asarray(grey)
    if g.ndim != 2:
        raise ValueError(f"fast-Hessian needs a grey image, got shape {g.shape}")
    if g.dtype == np.uint8:
        f = g.astype(np.float64) / 255.0
    elif g.dtype == np.uint16:
        f = g.astype(np.float64) / 65535.0
    else:
        f = g.astype(np.float64)
    return cv2.integral(f, sdepth=cv2.CV_64F)


class _Sampler:
    """Box sums on a regular sample grid from one zero-padded integral image."""

    def __init__(self, ii: np.ndarray, pad: int) -> None:
        self.h, self.w = ii.shape[0] - 1, ii.shape[1] - 1
        self.pad = pad
        # Pad by repeating the edge rows/columns: above/left that repeats the integral's zero
        # row/column, below/right the totals, i.e. the image is zero outside, so every slice
        # below stays inside the array and sums are exact.
        self.ii = cv2.copyMakeBorder(ii, pad, pad, pad, pad, cv2.BORDER_REPLICATE)

    def box(self, dr: int, dc: int, rows: int, cols: int, step: int) -> np.ndarray:
        """Sum of the box with top-left (r + dr, c + dc) and size rows x cols for every sample
        (r, c) = (i * step, j * step) of the image."""
        p = self.pad
        r0, c0 = p + dr, p + dc
        r1, c1 = r0 + rows, c0 + cols
        hh = (self.h + step - 1) // step * step
        ww = (self.w + step - 1) // step * step
        ii = self.ii
        a = ii[r0:r0 + hh:step, c0:c0 + ww:step]
        b = ii[r0:r0 + hh:step, c1:c1 + ww:step]
        c = ii[r1:r1 + hh:step, c0:c0 + ww:step]
        d = ii[r1:r1 + hh:step, c1:c1 + ww:step]
        return (d - b) - (c - a)


def hessian_layer(sampler: _Sampler, size: int, step: int) -> tuple[np.ndarray, np.ndarray]:
    """det(H) and the Laplacian sign for filter ``size`` on the grid of ``step`` px.

    The box sums of the layout in the module docstring are taken from the integral image in two
    passes: first the difference of two integral rows (a band of image rows, every column), then
    the difference of two columns of that band; bands shared by two boxes are computed once.
    The row bands are exact in float64 and small enough after the first difference for float32.
    Responses whose filter leaves the image are 0.
    """
    l = size // 3
    b = (size - 1) // 2
    p = sampler.pad
    ii = sampler.ii
    hs = (sampler.h + step - 1) // step
    ws = (sampler.w + step - 1) // step
    H, W = hs * step, ws * step

    def rows(dr: int) -> np.ndarray:        # ii at rows r + dr of every sample row, all columns
        return ii[p + dr:p + dr + H:step, :]

    def cols(band: np.ndarray, dc: int) -> np.ndarray:
        return band[:, p + dc:p + dc + W:step]

    def rows_t(band: np.ndarray, dr: int) -> np.ndarray:
        return band[p + dr:p + dr + H:step, :]

    def colsel(dc: int) -> np.ndarray:      # ii at columns c + dc of every sample column, all rows
        return ii[:, p + dc:p + dc + W:step]

    # Dxx: rows r-l+1 .. r+l-1; full box cols c-b .. c+b, middle lobe cols c-l//2 .. c+l//2
    band = (rows(l) - rows(-l + 1)).astype(np.float32)
    dxx = (cols(band, b + 1) - cols(band, -b)) - 3.0 * (cols(band, l // 2 + 1) - cols(band, -(l // 2)))
    # Dyy: the same transposed
    band = (colsel(l) - colsel(-l + 1)).astype(np.float32)
    dyy = (rows_t(band, b + 1) - rows_t(band, -b)) - 3.0 * (rows_t(band, l // 2 + 1) - rows_t(band, -(l // 2)))
    # Dxy: l x l boxes above (rows r-l .. r-1) / below (r+1 .. r+l), left (c-l .. c-1) / right (c+1 .. c+l)
    top = (rows(0) - rows(-l)).astype(np.float32)
    bot = (rows(l + 1) - rows(1)).astype(np.float32)
    tl = cols(top, 0) - cols(top, -l)
    tr = cols(top, l + 1) - cols(top, 1)
    bl = cols(bot, 0) - cols(bot, -l)
    br = cols(bot, l + 1) - cols(bot, 1)
    dxy = (tr + bl) - (tl + br)
    inv_area = np.float32(1.0 / (size * size))
    dxx *= inv_area
    dyy *= inv_area
    dxy *= inv_area
    det = dxx * dyy - np.float32(0.81) * dxy * dxy
    lap = np.where(dxx + dyy >= 0, 1, -1).astype(np.int8)
    # Invalidate samples whose filter reaches outside the image.
    rr = np.arange(hs) * step
    cc = np.arange(ws) * step
    bad_r = (rr - b - 1 < 0) | (rr + b + 1 > sampler.h - 1)
    bad_c = (cc - b - 1 < 0) | (cc + b + 1 > sampler.w - 1)
    det[bad_r, :] = 0.0
    det[:, bad_c] = 0.0
    return det, lap


def _reference_layer(sampler: _Sampler, size: int, step: int) -> np.ndarray:
    """det(H) by eight independent box sums (OpenSURF's formulation; used by the tests)."""
    l = size // 3
    b = (size - 1) // 2
    dxx = sampler.box(-l + 1, -b, 2 * l - 1, size, step) - 3.0 * sampler.box(-l + 1, -(l // 2), 2 * l - 1, l, step)
    dyy = sampler.box(-b, -l + 1, size, 2 * l - 1, step) - 3.0 * sampler.box(-(l // 2), -l + 1, l, 2 * l - 1, step)
    dxy = (sampler.box(-l, 1, l, l, step) + sampler.box(1, -l, l, l, step)
           - sampler.box(-l, -l, l, l, step) - sampler.box(1, 1, l, l, step))
    a = 1.0 / (size * size)
    det = (dxx * a) * (dyy * a) - 0.81 * (dxy * a) ** 2
    rr = np.arange(det.shape[0]) * step
    cc = np.arange(det.shape[1]) * step
    det[(rr - b - 1 < 0) | (rr + b + 1 > sampler.h - 1), :] = 0.0
    det[:, (cc - b - 1 < 0) | (cc + b + 1 > sampler.w - 1)] = 0.0
    return det


def detect_fast_hessian(
    grey: np.ndarray,
    threshold: float = 2e-4,
    octaves: int = 3,
    init_step: int = 1,
    mask: np.ndarray | None = None,
    max_keypoints: int | None = None,
) -> HessianKeypoints:
    """Detect SURF fast-Hessian keypoints in a grey image.

    Args:
        grey: HxW grey image (uint8, uint16 or float in [0, 1]).
        threshold: minimum det(H) (area-normalised, image in [0, 1]; OpenSURF uses 4e-4).
        octaves: number of octaves (filter sizes 9..27, 15..51, 27..99, ...).
        init_step: sampling step of the first octave in px (doubles per octave).
        mask: optional HxW bool/uint8; keypoints only where the mask is non-zero.
        max_keypoints: keep only the strongest N (by response), if given.

    Returns:
        HessianKeypoints (sub-pixel positions in px, scale sigma in px).
    """
    ii = integral_image(grey)
    h, w = grey.shape[:2]
    max_size = octave_sizes(octaves - 1)[-1]
    sampler = _Sampler(ii, pad=max_size + 2 * init_step * 2 ** (octaves - 1) + 2)
    out_uv, out_s, out_r, out_l, out_o = [], [], [], [], []
    for o in range(octaves):
        sizes = octave_sizes(o)
        step = init_step * 2**o
        if sizes[-1] + 2 * step >= min(h, w):
            break
        layers = [hessian_layer(sampler, s, step) for s in sizes]
        stack = np.stack([d for d, _ in layers])          # (4, Hs, Ws)
        laps = np.stack([lp for _, lp in layers])
        # 3x3x3 NMS on the two inner layers: a candidate must exceed the threshold and be the
        # maximum of its 26 neighbours (3x3 dilation per layer, then the max over 3 layers).
        kernel = np.ones((3, 3), np.uint8)
        dil = [cv2.dilate(layer, kernel) for layer in stack]
        cand = np.zeros(stack.shape, bool)
        for li_ in (1, 2):
            mx = np.maximum(np.maximum(dil[li_ - 1], dil[li_]), dil[li_ + 1])
            cand[li_] = (stack[li_] >= mx) & (stack[li_] > threshold)
        cand[:, 0, :] = cand[:, -1, :] = False
        cand[:, :, 0] = cand[:, :, -1] = False
        li, ri, ci = np.nonzero(cand)
        if len(li) == 0:
            continue
        # Newton step: gradient and Hessian of the response in (x, y, scale) by central differences.
        S = stack.astype(np.float64)

        def at(dl: int, dr: int, dc: int) -> np.ndarray:
            return S[li + dl, ri + dr, ci + dc]

        v0 = at(0, 0, 0)
        dx = (at(0, 0, 1) - at(0, 0, -1)) / 2.0
        dy = (at(0, 1, 0) - at(0, -1, 0)) / 2.0
        ds = (at(1, 0, 0) - at(-1, 0, 0)) / 2.0
        dxx = at(0, 0, 1) + at(0, 0, -1) - 2 * v0
        dyy = at(0, 1, 0) + at(0, -1, 0) - 2 * v0
        dss = at(1, 0, 0) + at(-1, 0, 0) - 2 * v0
        dxy = (at(0, 1, 1) - at(0, 1, -1) - at(0, -1, 1) + at(0, -1, -1)) / 4.0
        dxs = (at(1, 0, 1) - at(1, 0, -1) - at(-1, 0, 1) + at(-1, 0, -1)) / 4.0
        dys = (at(1, 1, 0) - at(1, -1, 0) - at(-1, 1, 0) + at(-1, -1, 0)) / 4.0
        H = np.stack([
            np.stack([dxx, dxy, dxs], -1),
            np.stack([dxy, dyy, dys], -1),
            np.stack([dxs, dys, dss], -1),
        ], -2)
        g = np.stack([dx, dy, ds], -1)
        det = np.linalg.det(H)
        ok = np.abs(det) > 1e-30
        off = np.zeros_like(g)
        if ok.any():
            off[ok] = -np.linalg.solve(H[ok], g[ok][..., None])[..., 0]
        ok &= np.all(np.abs(off) < 0.5, axis=1)
        li, ri, ci, off = li[ok], ri[ok], ci[ok], off[ok]
        filt_step = sizes[1] - sizes[0]
        u = (ci + off[:, 0]) * step
        v = (ri + off[:, 1]) * step
        L = np.asarray(sizes, float)[li] + off[:, 2] * filt_step
        resp = v0[ok] + 0.5 * np.einsum("ij,ij->i", g[ok], off)
        out_uv.append(np.column_stack([u, v]))
        out_s.append(1.2 * L / 9.0)
        out_r.append(resp)
        out_l.append(laps[li, ri, ci])
        out_o.append(np.full(len(u), o))
    if not out_uv:
        return HessianKeypoints(np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0, np.int8), np.zeros(0, int))
    uv = np.concatenate(out_uv)
    kp = HessianKeypoints(uv, np.concatenate(out_s), np.concatenate(out_r),
                          np.concatenate(out_l).astype(np.int8), np.concatenate(out_o))
    keep = np.ones(len(uv), bool)
    if mask is not None:
        m = np.asarray(mask)
        iu = np.clip(np.rint(uv[:, 0]).astype(int), 0, w - 1)
        iv = np.clip(np.rint(uv[:, 1]).astype(int), 0, h - 1)
        keep &= m[iv, iu] > 0
    kp = _select(kp, keep)
    if max_keypoints is not None and len(kp) > max_keypoints:
        order = np.argsort(-kp.response)[:max_keypoints]
        kp = _select(kp, np.sort(order))
    return kp


def _select(kp: HessianKeypoints, idx: np.ndarray) -> HessianKeypoints:
    return HessianKeypoints(kp.uv_px[idx], kp.sigma_px[idx], kp.response[idx], kp.laplacian[idx], kp.octave[idx])
