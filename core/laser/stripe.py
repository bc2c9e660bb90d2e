"""Sub-pixel laser-stripe centre extraction: Steger's unbiased line detector, tuned for profile sensors.

Method (C. Steger, "An unbiased detector of curvilinear structures", PAMI 1998; paper 001 uses it
for the weld-stripe centreline):

1. **Coarse band search, per column, vectorised.** The image is averaged down by
   ``coarse_step`` rows (``cv2.resize`` INTER_AREA) and a min-of-sides ridge response
   ``D(r) - max(D(r - q), D(r + q))`` is formed; it is zero on flat areas *and* on step edges
   (the squares of a chessboard) and equals the stripe contrast on a ridge. Its arg-max per
   column is the band centre; a second maximum outside the band, with at least
   ``doubled_ratio`` of the first one's contrast, marks a doubled line (a reflection).
2. **1-D refinement in the band.** Only the band (a strip of rows around the coarse centre of
   each column) is filtered with Gaussian derivative kernels along the column; a Newton step
   on the smoothed profile gives the centre pixel, and the two extrema of the first derivative
   give the line width.
3. **Full 2-D Hessian only at the centre pixels.** For each column a small patch is gathered
   around the centre pixel and its three neighbours in the column; the Gaussian derivatives
   (rx, ry, rxx, rxy, ryy, integrated-pixel kernels of scale ``sigma_px``) are evaluated there
   as one matrix product. The eigenvector n of the Hessian with the most negative eigenvalue
   lambda is the line normal; the sub-pixel centre is ``p + t n`` with
   ``t = -(rx nx + ry ny) / lambda``, accepted when it lies inside the pixel (|t n| <= 0.5).
4. In profile mode (default) the point is moved along the local line direction to the pixel
   column, giving exactly one (u = column, v) per column; with ``all_points`` every ridge pixel
   of the band(s) is reported with its raw Steger position (several per column where the line
   is steep, both lines where it is doubled).

Per point: sub-pixel (u, v) px, peak intensity (raw DN, max of the three pixels at the centre),
width_px and flags. ``width_px`` is the Gaussian sigma of the stripe across the line (px) with
the detector's own smoothing removed: ``sqrt(S^2 - sigma^2)``, S from the distance between
the gradient extrema (2 S for a Gaussian profile). Flags: ``FLAG_SATURATED`` (a centre pixel at
the saturation level: the centre of a clipped stripe is less certain), ``FLAG_WEAK`` (smoothed
ridge contrast below ``weak_contrast_dn``), ``FLAG_DOUBLED`` (a second line in the same column:
a reflection; which one is true cannot be told from the image alone).

Thresholds are in 8-bit DN and scaled by ``(max count) / 255`` for 10..16-bit images.
Orientation "horizontal" means the stripe runs across the image (one point per column, the
profile-sensor layout); "vertical" processes the transposed image (one point per row);
"auto" picks the one whose coarse search finds the stripe in more columns/rows.
Colour images: ``channel`` "auto" uses the colour excess ``c - mean(other two)`` of the
dominant laser colour when there is one (it removes grey texture such as a chessboard), else
the grey image. Image coordinates: (u, v) = (column, row), origin at the top-left pixel centre.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from math import erf, sqrt

import cv2
import numpy as np

from core.errors import InputError

FLAG_SATURATED = 1
FLAG_WEAK = 2
FLAG_DOUBLED = 4

FLAG_NAMES = {FLAG_SATURATED: "saturated", FLAG_WEAK: "weak", FLAG_DOUBLED: "doubled"}

ORIENTATIONS = ("horizontal", "vertical", "auto")
CHANNELS = ("auto", "grey", "blue", "green", "red")


@dataclass(frozen=True)
class StripeParams:
    """Detector settings (pixel quantities in px, thresholds in 8-bit DN).

    Attributes:
        sigma_px: scale of the Gaussian derivative kernels. Any value works for Gaussian stripes;
            larger values average more speckle along the line.
        max_width_px: largest stripe sigma expected (sets the band and the width search).
        min_contrast_dn: smoothed ridge contrast below which a column has no stripe.
        weak_contrast_dn: contrast below which a point is flagged weak.
        doubled_ratio: a second line with at least this fraction of the first one's coarse
            contrast flags the column as doubled.
        saturation_dn: counts at which a pixel is saturated (None: the image type's maximum).
        orientation: "horizontal" (one point per column), "vertical" (per row) or "auto".
        channel: colour handling for BGR images, see the module docstring.
        all_points: report every ridge pixel of the band(s) instead of one point per column.
        coarse_step: row decimation of the coarse band search.
        min_normal: per-column mode rejects points whose normal is closer than this cosine to
            the column direction (a line steeper than ~78 deg is not a per-column profile).
    """

    sigma_px: float = 2.0
    max_width_px: float = 4.0
    min_contrast_dn: float = 8.0
    weak_contrast_dn: float = 20.0
    doubled_ratio: float = 0.25
    saturation_dn: float | None = None
    orientation: str = "horizontal"
    channel: str = "auto"
    all_points: bool = False
    coarse_step: int = 4
    min_normal: float = 0.2

    def validated(self) -> "StripeParams":
        if self.orientation not in ORIENTATIONS:
            raise InputError(f"Unknown stripe orientation '{self.orientation}'; use one of {', '.join(ORIENTATIONS)}.")
        if self.channel not in CHANNELS:
            raise InputError(f"Unknown colour channel '{self.channel}'; use one of {', '.join(CHANNELS)}.")
        if not 0.7 <= self.sigma_px <= 10:
            raise InputError(f"sigma_px {self.sigma_px} is out of range (0.7 .. 10 px).")
        if self.coarse_step < 1:
            raise InputError("coarse_step must be >= 1.")
        return self


@dataclass
class StripePoints:
    """Stripe centre points of one image.

    Attributes:
        u, v: sub-pixel image coordinates (px), (N,) float64.
        intensity: raw peak intensity at the centre (DN of the analysed channel), (N,).
        width_px: stripe Gaussian sigma across the line (px), (N,).
        contrast: smoothed ridge contrast (DN), (N,).
        flags: bit set of FLAG_SATURATED | FLAG_WEAK | FLAG_DOUBLED, (N,) int32.
        normal: unit line normal (nu, nv) per point, (N, 2).
        orientation: "horizontal" (points indexed by column) or "vertical" (by row).
        image_size: (width, height) px of the analysed image.
        channel: the channel that was analysed ("grey", "green excess", ...).
    """

    u: np.ndarray
    v: np.ndarray
    intensity: np.ndarray
    width_px: np.ndarray
    contrast: np.ndarray
    flags: np.ndarray
    normal: np.ndarray
    orientation: str = "horizontal"
    image_size: tuple[int, int] = (0, 0)
    channel: str = "grey"
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.u.shape[0])

    @property
    def uv(self) -> np.ndarray:
        """(N, 2) sub-pixel (u, v) px."""
        return np.column_stack([self.u, self.v])

    def as_rows(self) -> np.ndarray:
        """(N, 5) [u, v, intensity, width_px, flags] (the CLI's JSON layout)."""
        return np.column_stack([self.u, self.v, self.intensity, self.width_px, self.flags.astype(float)])

    def select(self, keep: np.ndarray) -> "StripePoints":
        """A copy with only the points where ``keep`` (bool mask or indices)."""
        return replace(self, u=self.u[keep], v=self.v[keep], intensity=self.intensity[keep],
                       width_px=self.width_px[keep], contrast=self.contrast[keep], flags=self.flags[keep],
                       normal=self.normal[keep], meta=dict(self.meta))

    def good(self) -> "StripePoints":
        """Only the points without any flag."""
        return self.select(self.flags == 0)

    def flag_counts(self) -> dict[str, int]:
        return {name: int(np.count_nonzero(self.flags & bit)) for bit, name in FLAG_NAMES.items()}

    @staticmethod
    def empty(orientation: str = "horizontal", image_size: tuple[int, int] = (0, 0), channel: str = "grey") -> "StripePoints":
        z = np.zeros(0)
        return StripePoints(z, z.copy(), z.copy(), z.copy(), z.copy(), np.zeros(0, np.int32), np.zeros((0, 2)),
                            orientation, image_size, channel)


# =========================================================================== kernels
def _phi(x: np.ndarray) -> np.ndarray:
    return np.exp(-0.5 * x * x) / sqrt(2 * np.pi)


def gaussian_kernels(sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integrated-pixel Gaussian correlation kernels (h0, h1, h2) of scale ``sigma`` px.

    ``sum_k h_n[k] f(x + k)`` is the n-th derivative of the Gaussian-smoothed signal at x, with
    Steger's kernels (integrals of the Gaussian derivatives over each pixel), truncated at 3 sigma.
    """
    K = int(np.ceil(3.0 * sigma))
    k = np.arange(-K, K + 1, dtype=np.float64)
    cdf = np.vectorize(lambda x: 0.5 * (1 + erf(x / sqrt(2))))
    a, b = (k - 0.5) / sigma, (k + 0.5) / sigma
    h0 = cdf(b) - cdf(a)
    # derivative of the Gaussian g(x) = phi(x/s)/s: g'(x) = -x/s^2 g(x)
    g = lambda x: _phi(x / sigma) / sigma  # noqa: E731
    gp = lambda x: -x / sigma**2 * g(x)  # noqa: E731
    h1 = g(k - 0.5) - g(k + 0.5)
    h2 = gp(k - 0.5) - gp(k + 0.5)
    h2 = -h2  # second derivative of the smoothed signal: sum G''(k) f(x+k), integrated
    # No renormalisation: re-scaling truncated kernels to be exact on polynomials biases the
    # ratio r'/r'' (checked: up to 0.015 px at sigma 3); the pure integrals are unbiased.
    return h0.astype(np.float32), h1.astype(np.float32), h2.astype(np.float32)


# =========================================================================== intensity
def intensity_image(image: np.ndarray, channel: str = "auto") -> tuple[np.ndarray, str]:
    """The single-channel image the detector analyses, and its name.

    Grey images pass through. BGR images: "grey" (luma), "blue"/"green"/"red" (that channel's
    excess over the mean of the other two, clipped at 0, same dtype), or "auto": the excess of
    the dominant colour when its 99.9th percentile is >= 20 DN (8-bit scale) and twice that of
    the other colours, else grey.
    """
    img = np.asarray(image)
    if img.ndim == 2:
        return img, "grey"
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise InputError(f"Expected a grey or BGR image, got an array of shape {img.shape}.")
    img = img[..., :3]
    names = ("blue", "green", "red")
    if channel == "grey":
        return cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2GRAY), "grey"

    def excess(c: int, a: np.ndarray) -> np.ndarray:
        f = a.astype(np.float32)
        o = [i for i in range(3) if i != c]
        return np.clip(f[..., c] - 0.5 * (f[..., o[0]] + f[..., o[1]]), 0, None)

    if channel == "auto":
        sub = img[::4, ::4]
        scale = _dn_scale(img.dtype)
        p = np.array([np.percentile(excess(c, sub), 99.9) for c in range(3)])
        order = np.argsort(p)[::-1]
        if p[order[0]] >= 20 * scale and p[order[0]] >= 2 * max(p[order[1]], 1e-9):
            c = int(order[0])
        else:
            return cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2GRAY), "grey"
    else:
        c = names.index(channel)
    e = excess(c, img)
    return np.rint(e).astype(img.dtype), f"{names[c]} excess"


def _dn_scale(dtype: np.dtype) -> float:
    if np.issubdtype(dtype, np.integer):
        return float(np.iinfo(dtype).max) / 255.0
    return 1.0


def _saturation_level(dtype: np.dtype, params: StripeParams, actual_max: float) -> float:
    if params.saturation_dn is not None:
        return float(params.saturation_dn)
    if dtype == np.uint8:
        return 255.0
    if np.issubdtype(dtype, np.integer):
        # 10/12/14-bit data in uint16: the smallest bit depth that holds the frame's maximum
        for bits in (10, 12, 14, 16):
            if actual_max <= 2**bits - 1:
                return float(2**bits - 1)
    return float("inf")


# =========================================================================== coarse
@dataclass
class _Coarse:
    centre: np.ndarray      # (W,) int band centre row (full resolution)
    contrast: np.ndarray    # (W,) float coarse ridge contrast (DN)
    second: np.ndarray      # (W,) int second band centre row, -1 if none
    second_contrast: np.ndarray


def _coarse(img: np.ndarray, params: StripeParams, mask: np.ndarray | None, scale: float) -> _Coarse:
    """Per-column band search on a row-decimated image (see the module docstring)."""
    H, W = img.shape
    f = max(1, min(int(params.coarse_step), max(1, H // 8)))
    Hd = H // f
    if f > 1:
        D = cv2.resize(img[: Hd * f], (W, Hd), interpolation=cv2.INTER_AREA).astype(np.int16)
    else:
        D = img.astype(np.int16)
    S = float(np.hypot(params.sigma_px, params.max_width_px))
    q = max(1, int(np.ceil((2.5 * params.max_width_px + 1.0) / f)))
    if 2 * q + 1 >= Hd:
        q = max(1, (Hd - 1) // 3)
    R = np.zeros_like(D)
    side = np.maximum(D[: Hd - 2 * q], D[2 * q:])
    R[q: Hd - q] = D[q: Hd - q] - side
    if mask is not None:
        md = cv2.resize(mask.astype(np.uint8)[: Hd * f], (W, Hd), interpolation=cv2.INTER_AREA) if f > 1 else mask.astype(np.uint8)
        R[md == 0] = 0
    Rt = cv2.transpose(R)  # (W, Hd): one row per image column, contiguous
    p1 = np.argmax(Rt, axis=1)
    cols = np.arange(W)
    c1 = Rt[cols, p1].astype(np.float32)
    # second line: suppress the first band (the stripe's own width plus a margin), take the next max
    sup = int(np.ceil((3.0 * S + 2.0) / f)) + 1
    rr = np.arange(Hd)[None, :]
    R2 = np.where(np.abs(rr - p1[:, None]) <= sup, np.int16(0), Rt)
    p2 = np.argmax(R2, axis=1)
    c2 = R2[cols, p2].astype(np.float32)
    centre = (p1 * f + (f - 1) // 2).astype(np.int64)
    second = np.where(c2 > 0, p2 * f + (f - 1) // 2, -1).astype(np.int64)
    return _Coarse(centre, c1, second, c2)


# =========================================================================== fine
def _column_strip(img: np.ndarray, centre: np.ndarray, cols: np.ndarray, half: int, K: int,
                  kernels: tuple[np.ndarray, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Raw rows centre-half..centre+half of each column, and their y-filtered derivatives.

    Returns (raw (2h+1, n) float32, Y0, Y1, Y2) where Yn are the n-th derivative along the column
    of the Gaussian-smoothed column signal (1-D, exact per column).
    """
    H, W = img.shape
    off = np.arange(-half - K, half + K + 1)
    rows = np.clip(centre[None, :] + off[:, None], 0, H - 1)
    raw = img[rows, cols[None, :]].astype(np.float32)
    one = np.ones(1, np.float32)
    Y = [cv2.sepFilter2D(raw, cv2.CV_32F, one, k, borderType=cv2.BORDER_REPLICATE)[K: raw.shape[0] - K] for k in kernels]
    return raw[K: raw.shape[0] - K], Y[0], Y[1], Y[2]


def _parabola_peak(y_m: np.ndarray, y_0: np.ndarray, y_p: np.ndarray) -> np.ndarray:
    den = y_m - 2 * y_0 + y_p
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(np.abs(den) > 1e-12, 0.5 * (y_m - y_p) / den, 0.0)
    return np.clip(d, -0.5, 0.5)


def _width_sigma(Y1: np.ndarray, idx_c: np.ndarray, L: int) -> np.ndarray:
    """Half the distance between the first-derivative extrema around row idx_c (column signal), px."""
    n_rows, n = Y1.shape
    cols = np.arange(n)
    off = np.arange(-L, L + 1)
    rows = np.clip(idx_c[None, :] + off[:, None], 1, n_rows - 2)
    vals = Y1[rows, cols[None, :]]
    above = off[:, None] <= 0
    vmax = np.where(above, vals, -np.inf)
    vmin = np.where(~above | (off[:, None] == 0), vals, np.inf)
    ia = np.argmax(vmax, axis=0)
    ib = np.argmin(vmin, axis=0)
    ra, rb = rows[ia, cols], rows[ib, cols]
    da = _parabola_peak(Y1[ra - 1, cols], Y1[ra, cols], Y1[ra + 1, cols])
    db = _parabola_peak(-Y1[rb - 1, cols], -Y1[rb, cols], -Y1[rb + 1, cols])
    return 0.5 * ((rb + db) - (ra + da))


def _hessian_at(img: np.ndarray, rows0: np.ndarray, cols: np.ndarray, n_out: int, K: int,
                kernels: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """Gaussian derivatives at pixels (rows0 + m, cols), m = 0..n_out-1, for each column entry.

    A patch of (n_out + 2K) x (2K + 1) pixels is gathered per column; the y-filters are one
    matrix product, the x-filters a dot product with the centre column's kernels.
    Returns (rx, ry, rxx, rxy, ryy), each (n_out, n) float32.
    """
    H, W = img.shape
    h0, h1, h2 = kernels
    n_rows = n_out + 2 * K
    dr = np.arange(n_rows)[:, None, None]
    dc = np.arange(-K, K + 1)[None, None, :]
    r = np.clip(rows0[None, :, None] - K + dr, 0, H - 1)
    c = np.clip(cols[None, :, None] + dc, 0, W - 1)
    flat = (r * W + c).reshape(n_rows, -1)
    P = np.take(img.reshape(-1), flat).astype(np.float32)  # (n_rows, n * (2K+1))
    M = np.zeros((3 * n_out, n_rows), np.float32)
    for m in range(n_out):
        M[m, m: m + 2 * K + 1] = h0
        M[n_out + m, m: m + 2 * K + 1] = h1
        M[2 * n_out + m, m: m + 2 * K + 1] = h2
    A = (M @ P).reshape(3, n_out, -1, 2 * K + 1)  # y-filtered, (order, m, n, 2K+1)
    A0, A1, A2 = A[0], A[1], A[2]
    rx = A0 @ h1
    ry = A1 @ h0
    rxx = A0 @ h2
    rxy = A1 @ h1
    ryy = A2 @ h0
    return rx, ry, rxx, rxy, ryy


def _steger(rx, ry, rxx, rxy, ryy):
    """Per pixel: (t*nx, t*ny, nx, ny, lam) of Steger's line model (bright lines: lam < 0)."""
    tr = 0.5 * (rxx + ryy)
    dif = 0.5 * (rxx - ryy)
    root = np.sqrt(dif * dif + rxy * rxy)
    lam = tr - root  # most negative eigenvalue
    # eigenvector of [[rxx, rxy], [rxy, ryy]] for lam, the numerically stable of the two forms
    ax, ay = rxy, lam - rxx
    bx, by = lam - ryy, rxy
    use_a = (ax * ax + ay * ay) >= (bx * bx + by * by)
    nx = np.where(use_a, ax, bx)
    ny = np.where(use_a, ay, by)
    nn = np.sqrt(nx * nx + ny * ny)
    degenerate = nn < 1e-12
    nn = np.where(degenerate, 1.0, nn)
    nx = np.where(degenerate, 0.0, nx / nn)
    ny = np.where(degenerate, 1.0, ny / nn)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(lam < 0, -(rx * nx + ry * ny) / np.where(lam < 0, lam, -1.0), np.inf)
    return t * nx, t * ny, nx, ny, lam


# =========================================================================== main
def extract_stripe(image: np.ndarray, params: StripeParams | None = None, mask: np.ndarray | None = None) -> StripePoints:
    """Stripe centre points of a laser-line image.

    Args:
        image: HxW grey or HxWx3 BGR, uint8/uint16 (float images are taken as DN).
        params: detector settings (default StripeParams()).
        mask: optional HxW bool/uint8 region of interest; the stripe is searched only inside it
            and points outside it are dropped.

    Returns:
        StripePoints (u, v px; see the module docstring for the other fields).
    """
    params = (params or StripeParams()).validated()
    img, chan = intensity_image(image, params.channel)
    if img.dtype not in (np.uint8, np.uint16):
        img = np.clip(np.rint(img), 0, 65535).astype(np.uint16 if img.max() > 255 else np.uint8)
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape[:2] != img.shape[:2]:
            raise InputError(f"The stripe mask is {mask.shape[1]}x{mask.shape[0]} px but the image is "
                             f"{img.shape[1]}x{img.shape[0]} px.")
        mask = mask.astype(bool)
    H, W = img.shape
    if H < 16 or W < 16:
        raise InputError(f"The image is too small for stripe detection ({W}x{H} px).")
    orientation = params.orientation
    if orientation == "auto":
        orientation = _pick_orientation(img, params, mask)
    if orientation == "vertical":
        pts = _extract_columns(cv2.transpose(img), params, None if mask is None else cv2.transpose(mask.astype(np.uint8)).astype(bool))
        pts = replace(pts, u=pts.v, v=pts.u, normal=pts.normal[:, ::-1].copy(), orientation="vertical")
    else:
        pts = _extract_columns(img, params, mask)
    pts.image_size = (W, H)
    pts.channel = chan
    return pts


def _pick_orientation(img: np.ndarray, params: StripeParams, mask: np.ndarray | None) -> str:
    scale = _dn_scale(img.dtype)
    thr = params.min_contrast_dn * scale
    ch = _coarse(img, params, mask, scale)
    cv_ = _coarse(cv2.transpose(img), params, None if mask is None else cv2.transpose(mask.astype(np.uint8)).astype(bool), scale)
    fh = np.mean(ch.contrast >= thr)
    fv = np.mean(cv_.contrast >= thr)
    return "vertical" if fv > fh else "horizontal"


def _extract_columns(img: np.ndarray, params: StripeParams, mask: np.ndarray | None) -> StripePoints:
    """The detector for a stripe running across the image (one band per column)."""
    H, W = img.shape
    scale = _dn_scale(img.dtype)
    sat = _saturation_level(img.dtype, params, float(img.max()))
    min_c = params.min_contrast_dn * scale
    weak_c = params.weak_contrast_dn * scale
    s = float(params.sigma_px)
    kernels = gaussian_kernels(s)
    K = (kernels[0].size - 1) // 2
    coarse = _coarse(img, params, mask, scale)
    f = max(1, min(int(params.coarse_step), max(1, H // 8)))

    cand = np.nonzero(coarse.contrast >= 0.5 * min_c)[0]
    doubled_col = np.zeros(W, bool)
    doubled_col[cand] = (coarse.second[cand] >= 0) & (coarse.second_contrast[cand] >= np.maximum(
        params.doubled_ratio * coarse.contrast[cand], min_c))
    if cand.size == 0:
        return StripePoints.empty("horizontal", (W, H))

    bands = [(cand, coarse.centre[cand], np.zeros(cand.size, bool))]
    if params.all_points:
        dc = cand[doubled_col[cand]]
        if dc.size:
            bands.append((dc, coarse.second[dc], np.ones(dc.size, bool)))

    out = []
    for cols, centre, is_second in bands:
        res = _fine(img, cols, centre, params, kernels, K, f, sat, min_c, weak_c)
        if res is None:
            continue
        ucol, u, v, inten, width, contrast, nx, ny, flags = res
        flags = flags | np.where(doubled_col[ucol], FLAG_DOUBLED, 0).astype(np.int32)
        out.append((u, v, inten, width, contrast, flags, nx, ny))
    if not out:
        return StripePoints.empty("horizontal", (W, H))
    u, v, inten, width, contrast, flags, nx, ny = (np.concatenate(a) for a in zip(*out))
    if mask is not None and u.size:
        ui = np.clip(np.rint(u).astype(int), 0, W - 1)
        vi = np.clip(np.rint(v).astype(int), 0, H - 1)
        keep = mask[vi, ui]
        u, v, inten, width, contrast, flags, nx, ny = (a[keep] for a in (u, v, inten, width, contrast, flags, nx, ny))
    order = np.lexsort((v, u))
    pts = StripePoints(u[order].astype(np.float64), v[order].astype(np.float64), inten[order].astype(np.float64),
                       width[order].astype(np.float64), contrast[order].astype(np.float64),
                       flags[order].astype(np.int32), np.column_stack([nx[order], ny[order]]).astype(np.float64),
                       "horizontal", (W, H))
    return pts


def _fine(img, cols, centre, params, kernels, K, f, sat, min_c, weak_c):
    """Steger refinement of the bands ``centre`` (full-res rows) of columns ``cols``."""
    H, W = img.shape
    s = float(params.sigma_px)
    S_max = float(np.hypot(s, params.max_width_px))
    L = int(np.ceil(2.0 * S_max)) + 1
    search = f + 1
    half = search + L + 2
    raw, Y0, Y1, Y2 = _column_strip(img, centre, cols, half, K, kernels)
    n = cols.size
    idx = np.arange(n)
    # centre pixel: max of the smoothed profile near the coarse centre, then one Newton step
    win = slice(half - search, half + search + 1)
    i0 = np.argmax(Y0[win], axis=0) + (half - search)
    y1, y2 = Y1[i0, idx], Y2[i0, idx]
    with np.errstate(divide="ignore", invalid="ignore"):
        step = np.where(y2 < 0, -y1 / np.where(y2 < 0, y2, -1.0), 0.0)
    step = np.clip(step, -1.5, 1.5)
    i1 = np.clip(np.rint(i0 + step).astype(np.int64), L + 1, 2 * half - L - 1)
    row1 = centre + (i1 - half)  # absolute row of the centre pixel
    S_col = _width_sigma(Y1, i1, L)

    if params.all_points:
        Rb = int(np.ceil(1.5 * S_max)) + 1
        n_out = 2 * Rb + 1
        rows0 = row1 - Rb
    else:
        n_out = 3
        rows0 = row1 - 1
    rx, ry, rxx, rxy, ryy = _hessian_at(img, rows0, cols, n_out, K, kernels)
    tnx, tny, nx, ny, lam = _steger(rx, ry, rxx, rxy, ryy)
    S_n = np.abs(ny) * S_col[None, :]
    S_n = np.where(np.abs(ny) > 0.3, S_n, S_col[None, :])  # steep lines: the column width is a poor proxy
    # Newton-step correction for a Gaussian profile of smoothed sigma S: the one-step estimate
    # is e = t / (1 - t^2 / S^2), so t = 2 e / (1 + sqrt(1 + 4 e^2 / S^2)) (removes the
    # sub-pixel-phase bias, up to 0.015 px at |t| = 0.5).
    with np.errstate(invalid="ignore", over="ignore"):
        e2 = tnx * tnx + tny * tny
        corr = 2.0 / (1.0 + np.sqrt(1.0 + 4.0 * e2 / np.maximum(S_n, 0.5) ** 2))
    corr = np.where(np.isfinite(corr), corr, 1.0)
    tnx, tny = tnx * corr, tny * corr
    inside = (np.abs(tnx) <= 0.5) & (np.abs(tny) <= 0.5) & (lam < 0)
    contrast = -lam * np.maximum(S_n, s) ** 2
    ok = inside & (contrast >= min_c) & (rows0[None, :] + np.arange(n_out)[:, None] >= 0) & (
        rows0[None, :] + np.arange(n_out)[:, None] < H)

    if params.all_points:
        m_idx, c_idx = np.nonzero(ok)
        prow = rows0[c_idx] + m_idx
        u = cols[c_idx] + tnx[m_idx, c_idx]
        v = prow + tny[m_idx, c_idx]
        nxs, nys = nx[m_idx, c_idx], ny[m_idx, c_idx]
        con = contrast[m_idx, c_idx]
        sc = S_col[c_idx]
        ucol = cols[c_idx]
    else:
        ok &= np.abs(ny) >= params.min_normal
        # one point per column: the accepted candidate with the smallest offset
        dist = np.where(ok, tnx * tnx + tny * tny, np.inf)
        best = np.argmin(dist, axis=0)
        good = np.isfinite(dist[best, idx])
        c_idx = idx[good]
        m_idx = best[good]
        prow = rows0[c_idx] + m_idx
        nxs, nys = nx[m_idx, c_idx], ny[m_idx, c_idx]
        t = tnx[m_idx, c_idx] * nxs + tny[m_idx, c_idx] * nys  # signed offset along n
        # move along the line direction to the column: v = row + t / ny
        u = cols[c_idx].astype(np.float64)
        v = prow + t / nys
        con = contrast[m_idx, c_idx]
        sc = S_col[c_idx]
        ucol = cols[c_idx]
    if u.size == 0:
        return None
    # width across the line
    Sn = np.where(np.abs(nys) > 0.3, sc * np.abs(nys), sc)
    width = np.sqrt(np.maximum(Sn * Sn - s * s - 1.0 / 6.0, 0.0))  # minus the two pixel boxes (1/12 each)
    # raw peak intensity: max of the three pixels around the centre along the column
    vi = np.clip(np.rint(v).astype(np.int64), 0, H - 1)
    ui = np.clip(np.rint(u).astype(np.int64), 0, W - 1)
    trio = np.stack([img[np.clip(vi + d, 0, H - 1), ui] for d in (-1, 0, 1)])
    inten = trio.max(axis=0).astype(np.float64)
    flags = np.zeros(u.size, np.int32)
    flags |= np.where(inten >= sat, FLAG_SATURATED, 0).astype(np.int32)
    flags |= np.where(con < weak_c, FLAG_WEAK, 0).astype(np.int32)
    return ucol, u, v, inten, width, con, nxs, nys, flags


# =========================================================================== baselines
def centroid_columns(image: np.ndarray, min_contrast_dn: float = 8.0, half_band_px: int = 8, channel: str = "auto") -> StripePoints:
    """Plain grey-centroid baseline: per column, the intensity centroid around the brightest pixel.

    Weights are the intensity above the midpoint between the band minimum and the peak
    (a common half-maximum threshold). No sub-pixel model, no normal, no flags.
    """
    img, chan = intensity_image(image, channel)
    H, W = img.shape
    f = img.astype(np.float32)
    r0 = np.argmax(cv2.transpose(img), axis=1)
    off = np.arange(-half_band_px, half_band_px + 1)
    rows = np.clip(r0[None, :] + off[:, None], 0, H - 1)
    band = f[rows, np.arange(W)[None, :]]
    lo, hi = band.min(axis=0), band.max(axis=0)
    thr = 0.5 * (lo + hi)
    w = np.clip(band - thr[None, :], 0, None)
    sw = w.sum(axis=0)
    ok = (hi - lo >= min_contrast_dn * _dn_scale(img.dtype)) & (sw > 0)
    v = (w * rows).sum(axis=0)[ok] / sw[ok]
    u = np.arange(W)[ok].astype(np.float64)
    n = u.size
    return StripePoints(u, v.astype(np.float64), hi[ok].astype(np.float64), np.zeros(n), (hi - lo)[ok].astype(np.float64),
                        np.zeros(n, np.int32), np.tile([0.0, 1.0], (n, 1)), "horizontal", (W, H), chan)


def steger_full_image(image: np.ndarray, sigma_px: float = 2.0, min_contrast_dn: float = 8.0,
                      width_px: float = 2.0, channel: str = "auto") -> StripePoints:
    """Plain full-image Steger (the textbook version, the benchmark's second baseline).

    All five Gaussian derivatives over the whole image (``cv2.sepFilter2D``), Hessian eigen-
    decomposition at every pixel, every pixel whose line point lies inside it and whose
    contrast ``-lambda * (sigma^2 + width^2)`` exceeds the threshold. Returns all ridge points.
    """
    img, chan = intensity_image(image, channel)
    H, W = img.shape
    f = img.astype(np.float32)
    h0, h1, h2 = gaussian_kernels(sigma_px)
    rx = cv2.sepFilter2D(f, cv2.CV_32F, h1, h0)
    ry = cv2.sepFilter2D(f, cv2.CV_32F, h0, h1)
    rxx = cv2.sepFilter2D(f, cv2.CV_32F, h2, h0)
    rxy = cv2.sepFilter2D(f, cv2.CV_32F, h1, h1)
    ryy = cv2.sepFilter2D(f, cv2.CV_32F, h0, h2)
    tnx, tny, nx, ny, lam = _steger(rx, ry, rxx, rxy, ryy)
    ok = (np.abs(tnx) <= 0.5) & (np.abs(tny) <= 0.5) & (-lam * (sigma_px**2 + width_px**2) >= min_contrast_dn * _dn_scale(img.dtype))
    vv, uu = np.nonzero(ok)
    u = uu + tnx[vv, uu]
    v = vv + tny[vv, uu]
    con = (-lam[vv, uu] * (sigma_px**2 + width_px**2)).astype(np.float64)
    n = u.size
    return StripePoints(u.astype(np.float64), v.astype(np.float64), f[vv, uu].astype(np.float64), np.zeros(n), con,
                        np.zeros(n, np.int32), np.column_stack([nx[vv, uu], ny[vv, uu]]).astype(np.float64),
                        "horizontal", (W, H), chan)


def per_column(points: StripePoints, width: int | None = None) -> np.ndarray:
    """v at each integer column (NaN where no point): the strongest point per column, moved along
    its line direction to the column centre. For comparing any point set with per-column truth."""
    W = width or points.image_size[0]
    out = np.full(W, np.nan)
    if len(points) == 0:
        return out
    col = np.rint(points.u).astype(np.int64)
    ok = (col >= 0) & (col < W)
    nx, ny = points.normal[:, 0], points.normal[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        v_col = np.where(np.abs(ny) > 1e-6, points.v + (col - points.u) * (-nx / ny), points.v)
    order = np.argsort(points.contrast[ok])
    out[col[ok][order]] = v_col[ok][order]  # later (stronger) points overwrite weaker ones
    return out
