"""Sub-pixel laser-stripe centre extraction: Steger's unbiased line detector, tuned for profile sensors.

Method (C. Steger, "An unbiased detector of curvilinear structures", PAMI 1998; paper 001 uses it
for the weld-stripe centreline):

1. **Coarse band search, per column, vectorised.** The image is summed down by
   ``coarse_step`` rows and a min-of-sides ridge response ``D(r) - max(D(r - q), D(r + q))`` is
   formed; it is zero on flat areas *and* on step edges (the squares of a chessboard) and equals
   the stripe contrast on a ridge. Its arg-max per column is the band centre; a second maximum
   outside the band, with at least ``doubled_ratio`` of the first one's contrast, marks a
   doubled line (a reflection).
2. **1-D refinement in the band.** Only the band (a strip of rows around the coarse centre of
   each column, gathered from the padded frame through a sliding-window view: no full-frame
   transpose or filter) is filtered with Gaussian derivative kernels along the column; a Newton
   step on the smoothed profile gives the centre pixel, the two extrema of the first derivative
   the line width, and the smoothed profile 2.5 widths either side the background step.
3. **Full 2-D Hessian only at the centre pixels.** For each column a small patch is gathered
   around the centre pixel and its two neighbours in the column; the Gaussian derivatives
   (rx, ry, rxx, rxy, ryy, integrated-pixel kernels of scale ``sigma_px``) are evaluated there
   by two small stacked matrix products (across, then along the column). The eigenvector n of
   the Hessian with the most negative eigenvalue lambda is the line normal; the sub-pixel
   centre is ``p + t n`` with ``t = -(rx nx + ry ny) / lambda``, accepted when it lies inside the
   pixel (|t n| <= 0.5) and the other eigenvalue is small (a line, not a saddle or a spot).
4. In profile mode (default) the point is moved along the local line direction to the pixel
   column, giving exactly one (u = column, v) per column; with ``all_points`` every ridge pixel
   of the band(s) is reported with its raw Steger position (several per column where the line
   is steep, both lines where it is doubled).
5. **Continuity (profile mode).** A laser line is a continuous narrow ridge across many
   columns: points are chained with their neighbours (at most ``RUN_GAP_PX`` columns apart,
   within ``RUN_TOL_PX`` of the line continued along its local direction) and chains shorter
   than ``min_run_px`` columns are dropped (the X-corners of a chessboard, specks, texture).
   Widths above ``max_width_px`` are judged on the median of neighbouring points.

Per point: sub-pixel (u, v) px, peak intensity (raw DN, max of the three pixels at the centre),
width_px and flags. ``width_px`` is the Gaussian sigma of the stripe across the line (px) with
the detector's own smoothing removed: ``sqrt(S^2 - sigma^2)``, S from the distance between
the gradient extrema (2 S for a Gaussian profile). Flags: ``FLAG_SATURATED`` (a centre pixel at
the saturation level: the centre of a clipped stripe is less certain), ``FLAG_WEAK`` (smoothed
ridge contrast below ``weak_contrast_dn``), ``FLAG_DOUBLED`` (a second line in the same column:
a reflection; which one is true cannot be told from the image alone), ``FLAG_EDGE`` (the
background differs across the line by more than ``edge_ratio`` of its contrast: the line lies
on a printed edge or a shadow border, which pulls its intensity centre by up to pixels).

Thresholds are in 8-bit DN and scaled by ``full scale / 255``, the full scale of uint16 frames
being the smallest of 10/12/14/16 bits that holds the frame's maximum.
Orientation "horizontal" means the stripe runs across the image (one point per column, the
profile-sensor layout); "vertical" processes the transposed image (one point per row);
"auto" picks the direction in which continuous coarse runs cover more pixels (per column for a
line within 45 deg of the rows, whatever the image's aspect ratio).
Colour images: ``channel`` "auto" uses the colour excess ``c - mean(other two)`` of the
dominant laser colour when there is one (it removes grey texture such as a chessboard), else
the grey image. Image coordinates: (u, v) = (column, row), origin at the top-left pixel centre.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache
from math import erf, sqrt

import cv2
import numpy as np
from scipy.ndimage import median_filter

from core.errors import InputError

FLAG_SATURATED = 1
FLAG_WEAK = 2
FLAG_DOUBLED = 4
#: bit 8 is left free (the live pipeline's per-column "lost" flag, core.laser.live.FLAG_LOST)
FLAG_EDGE = 16

FLAG_NAMES = {FLAG_SATURATED: "saturated", FLAG_WEAK: "weak", FLAG_DOUBLED: "doubled", FLAG_EDGE: "edge"}

ORIENTATIONS = ("horizontal", "vertical", "auto")
CHANNELS = ("auto", "grey", "blue", "green", "red")


@dataclass(frozen=True)
class StripeParams:
    """Detector settings (pixel quantities in px, thresholds in 8-bit DN).

    Attributes:
        sigma_px: scale of the Gaussian derivative kernels; None (default) picks it per image
            from the measured stripe width w as clip(w + 0.5, 2, 3) px in 0.25 px steps (close
            to the matched filter, which averages the most speckle without curvature bias).
        max_width_px: largest stripe sigma expected (sets the band and the width search);
            wider ridges (background texture, glare) are rejected.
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
        min_run_px: per-column mode keeps only points in continuous runs of at least this many
            columns (a laser line is a continuous ridge; chessboard X-corners, specks and texture
            give fragments of a few columns); 0 or 1 keeps every point.
        edge_ratio: a point whose smoothed background 2.5 widths either side of the line differs
            by more than this fraction of the line's contrast lies on an intensity step (a printed
            black/white edge, a shadow border), which pulls the centre: flagged FLAG_EDGE.
    """

    sigma_px: float | None = None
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
    min_run_px: int = 12
    edge_ratio: float = 0.25

    def validated(self) -> "StripeParams":
        if self.orientation not in ORIENTATIONS:
            raise InputError(f"Unknown stripe orientation '{self.orientation}'; use one of {', '.join(ORIENTATIONS)}.")
        if self.channel not in CHANNELS:
            raise InputError(f"Unknown colour channel '{self.channel}'; use one of {', '.join(CHANNELS)}.")
        if self.sigma_px is not None and not 0.7 <= self.sigma_px <= 10:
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


@lru_cache(maxsize=64)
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
def intensity_image(image: np.ndarray, channel: str = "auto", params: "StripeParams | None" = None) -> tuple[np.ndarray, str]:
    """The single-channel image the detector analyses, and its name.

    Grey images pass through. BGR images: "grey" (luma), "blue"/"green"/"red" (that channel's
    excess over the mean of the other two, clipped at 0, same dtype: it removes grey texture
    such as a chessboard under a coloured laser), or "auto": the candidate (grey or one of the
    three excesses) in which the coarse band search sees a line in the most columns (or rows)
    *and* the fewest in the other direction - a laser line runs one way, texture both ways.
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
    if channel in names:
        return _excess(img, names.index(channel)), f"{channel} excess"
    params = params or StripeParams()
    cands = [(cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2GRAY), "grey")]
    cands += [(_excess(img, c), f"{names[c]} excess") for c in range(3)]
    scores = [_line_score(c[0], params)[0] for c in cands]
    return cands[int(np.argmax(scores))]


def _excess(img: np.ndarray, c: int) -> np.ndarray:
    f = img.astype(np.float32)
    o = [i for i in range(3) if i != c]
    e = np.clip(f[..., c] - 0.5 * (f[..., o[0]] + f[..., o[1]]), 0, None)
    return np.rint(e).astype(img.dtype)


def _line_score(img: np.ndarray, params: "StripeParams", mask: np.ndarray | None = None) -> tuple[float, str]:
    """(score, orientation): fraction of columns (rows) where the coarse search finds a ridge,
    minus that fraction in the other direction; the orientation with the larger fraction."""
    thr = params.min_contrast_dn * _dn_scale(img)
    fh = float(np.mean(_coarse(img, params, mask).contrast >= thr))
    fv = float(np.mean(_coarse(cv2.transpose(img), params, None if mask is None else np.ascontiguousarray(mask.T)).contrast >= thr))
    if params.orientation == "horizontal":
        return fh - fv, "horizontal"
    if params.orientation == "vertical":
        return fv - fh, "vertical"
    return abs(fh - fv), ("vertical" if fv > fh else "horizontal")


def _full_scale(img: np.ndarray) -> float:
    """Full-scale count of an image: 255 for 8 bit; for uint16 the smallest of 10/12/14/16 bits
    that holds the frame's maximum (10..14-bit cameras deliver uint16 frames); 255 for float."""
    if img.dtype == np.uint8:
        return 255.0
    if np.issubdtype(img.dtype, np.integer):
        m = float(img.max()) if img.size else 0.0
        for bits in (10, 12, 14, 16):
            if m <= 2**bits - 1:
                return float(2**bits - 1)
        return float(np.iinfo(img.dtype).max)
    return 255.0


def _dn_scale(img: np.ndarray) -> float:
    """Factor from the 8-bit DN thresholds to this image's counts (full scale / 255)."""
    return _full_scale(img) / 255.0


def _saturation_level(img: np.ndarray, params: StripeParams) -> float:
    if params.saturation_dn is not None:
        return float(params.saturation_dn)
    if np.issubdtype(img.dtype, np.integer):
        return _full_scale(img)
    return float("inf")


# =========================================================================== coarse
@dataclass
class _Coarse:
    centre: np.ndarray      # (W,) int band centre row (full resolution)
    contrast: np.ndarray    # (W,) float coarse ridge contrast (DN)
    second: np.ndarray      # (W,) int second band centre row, -1 if none
    second_contrast: np.ndarray


def _coarse_step(params: StripeParams, H: int) -> int:
    return max(1, min(int(params.coarse_step), max(1, H // 8)))


def _coarse(img: np.ndarray, params: StripeParams, mask: np.ndarray | None, second: bool = True) -> _Coarse:
    """Per-column band search on a row-decimated image (see the module docstring)."""
    H, W = img.shape
    f = _coarse_step(params, H)
    Hd = H // f
    D = img[0: Hd * f: f].astype(np.int32 if img.dtype == np.uint16 else np.int16)
    for k in range(1, f):
        D += img[k: Hd * f: f]
    q = max(1, int(np.ceil((2.5 * params.max_width_px + 1.0) / f)))
    if 2 * q + 1 >= Hd:
        q = max(1, (Hd - 1) // 3)
    R = np.zeros_like(D)
    np.subtract(D[q: Hd - q], np.maximum(D[: Hd - 2 * q], D[2 * q:]), out=R[q: Hd - q])
    if mask is not None:
        md = mask[0: Hd * f: f]
        for k in range(1, f):
            md = md | mask[k: Hd * f: f]
        R[~md] = 0
    Rt = cv2.transpose(R) if R.dtype != np.int32 else np.ascontiguousarray(R.T)  # (W, Hd)
    Rt = Rt.astype(np.int32, copy=False)  # numpy's arg-max is ~2.5x faster on int32 than on int16
    p1 = np.argmax(Rt, axis=1)
    cols = np.arange(W)
    c1 = Rt[cols, p1].astype(np.float32) / f
    centre = (p1 * f + (f - 1) // 2).astype(np.int64)
    if not second:
        return _Coarse(centre, c1, np.full(W, -1, np.int64), np.zeros(W, np.float32))
    # second line: suppress the first band (the stripe's own width plus a margin), take the next max
    S = float(np.hypot(params.sigma_px or SIGMA_FIRST_PX, params.max_width_px))
    sup = int(np.ceil((3.0 * S + 2.0) / f)) + 1
    R2 = Rt.copy()
    R2.reshape(-1)[(cols[:, None] * Hd + np.clip(p1[:, None] + np.arange(-sup, sup + 1)[None, :], 0, Hd - 1)).ravel()] = 0
    p2 = np.argmax(R2, axis=1)
    c2 = R2[cols, p2].astype(np.float32) / f
    second = np.where(c2 > 0, p2 * f + (f - 1) // 2, -1).astype(np.int64)
    return _Coarse(centre, c1, second, c2)


# =========================================================================== fine
class _Padded:
    """The analysed image with replicated borders, read through sliding-window views.

    Any window of image rows of any column (stage 1) and any (rows x columns) patch around a
    pixel (stage 2) is one in-bounds slice of the padded image, gathered without a transpose of
    the whole frame (the band is a few thousand pixels of a megapixel image)."""

    def __init__(self, img: np.ndarray, pad_rows: int, pad_cols: int) -> None:
        self.H, self.W = img.shape
        self.pr, self.pc = int(pad_rows), int(pad_cols)
        self.P = cv2.copyMakeBorder(img, self.pr, self.pr, self.pc, self.pc, cv2.BORDER_REPLICATE)

    def windows(self, cols: np.ndarray, row0: np.ndarray, length: int) -> np.ndarray:
        """(len(cols), length) raw values of image rows row0 .. row0+length-1 in each column."""
        V = np.lib.stride_tricks.sliding_window_view(self.P, length, axis=0)  # (H'-length+1, W', length)
        r = np.clip(row0 + self.pr, 0, V.shape[0] - 1)
        return V[r, np.clip(cols + self.pc, 0, V.shape[1] - 1)]

    def patches(self, cols: np.ndarray, row0: np.ndarray, length: int, K: int) -> np.ndarray:
        """(n, length, 2K+1): rows row0 .. row0+length-1 of the columns cols-K .. cols+K."""
        V = np.lib.stride_tricks.sliding_window_view(self.P, (length, 2 * K + 1))
        r = np.clip(row0 + self.pr, 0, V.shape[0] - 1)
        c = np.clip(cols - K + self.pc, 0, V.shape[1] - 1)
        return V[r, c]


def _parabola_peak(y_m: np.ndarray, y_0: np.ndarray, y_p: np.ndarray) -> np.ndarray:
    den = y_m - 2 * y_0 + y_p
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(np.abs(den) > 1e-12, 0.5 * (y_m - y_p) / den, 0.0)
    return np.clip(d, -0.5, 0.5)


def _width_sigma(Y1: np.ndarray, idx_c: np.ndarray, L: int) -> np.ndarray:
    """Half the distance between the first-derivative extrema around idx_c, px. Y1: (n, len),
    idx_c in [L + 1, len - L - 2] (the maximum within L above, the minimum within L below)."""
    n = Y1.shape[0]
    idx = np.arange(n)
    V = np.lib.stride_tricks.sliding_window_view(Y1, 2 * L + 3, axis=1)
    vals = V[idx, idx_c - L - 1]  # (n, 2L + 3): offsets -L-1 .. L+1
    ia = np.argmax(vals[:, 1: L + 2], axis=1) + 1          # offsets -L .. 0
    ib = np.argmin(vals[:, L + 1: 2 * L + 2], axis=1) + L + 1  # offsets 0 .. L
    da = _parabola_peak(vals[idx, ia - 1], vals[idx, ia], vals[idx, ia + 1])
    db = _parabola_peak(-vals[idx, ib - 1], -vals[idx, ib], -vals[idx, ib + 1])
    return 0.5 * ((ib + db) - (ia + da))


@lru_cache(maxsize=64)
def _column_bands(sigma: float, n_out: int) -> tuple[np.ndarray, np.ndarray]:
    """Kernel matrices of the 2-D stage at scale ``sigma``: ``across`` (2K+1, 3) = [h0 h1 h2]
    (filtering across the columns), ``along`` (3 n_out, n_out + 2K): row j n_out + m holds h_j
    at offset m (filtering along the column at the n_out output rows)."""
    h = gaussian_kernels(sigma)
    K = (h[0].size - 1) // 2
    across = np.ascontiguousarray(np.stack(h, axis=1))
    along = np.zeros((3 * n_out, n_out + 2 * K), np.float32)
    for j in range(3):
        for m in range(n_out):
            along[j * n_out + m, m: m + 2 * K + 1] = h[j]
    return across, along


def _hessian_at(im: _Padded, rows0: np.ndarray, cols: np.ndarray, n_out: int, sigma: float) -> tuple[np.ndarray, ...]:
    """Gaussian derivatives of scale ``sigma`` at pixels (rows0 + m, cols), m = 0..n_out-1.

    A patch of (n_out + 2K) rows x (2K + 1) columns is gathered per column entry; it is filtered
    across the columns (one small matrix product with [h0 h1 h2]), then along the column at the
    n_out output rows only (a second one). Stacked per-column products: no large BLAS call (no
    BLAS threads, predictable latency on a loaded machine). Returns (rx, ry, rxx, rxy, ryy), each
    (n_out, n) float32 (x = u = column, y = v = row).
    """
    across, along = _column_bands(float(sigma), int(n_out))
    K = (across.shape[0] - 1) // 2
    G = im.patches(cols, rows0 - K, n_out + 2 * K, K).astype(np.float32)  # (n, n_rows, 2K+1)
    X = G @ across   # (n, n_rows, 3): smoothed across, d/du, d2/du2
    Y = along @ X    # (n, 3 n_out, 3): rows = (h0 | h1 | h2 along the column) x output row
    a0, a1, a2 = Y[:, :n_out], Y[:, n_out: 2 * n_out], Y[:, 2 * n_out:]
    rx = a0[..., 1].T
    ry = a1[..., 0].T
    rxx = a0[..., 2].T
    rxy = a1[..., 1].T
    ryy = a2[..., 0].T
    return rx, ry, rxx, rxy, ryy


def _steger(rx, ry, rxx, rxy, ryy):
    """Per pixel: (t*nx, t*ny, nx, ny, lam) of Steger's line model (bright lines: lam < 0)."""
    tr = 0.5 * (rxx + ryy)
    dif = 0.5 * (rxx - ryy)
    root = np.sqrt(dif * dif + rxy * rxy)
    lam = tr - root  # most negative eigenvalue (across the line)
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
    neg = lam < 0
    t = np.divide(-(rx * nx + ry * ny), lam, out=np.full(lam.shape, np.inf, lam.dtype), where=neg)
    with np.errstate(invalid="ignore"):
        tnx = np.where(neg, t * nx, np.inf)
        tny = np.where(neg, t * ny, np.inf)
    return tnx, tny, nx, ny, lam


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
    img, chan = intensity_image(image, params.channel, params)
    if img.dtype not in (np.uint8, np.uint16):
        img = np.clip(np.rint(img), 0, 65535).astype(np.uint16 if float(np.max(img)) > 255 else np.uint8)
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
        pts = _extract_columns(cv2.transpose(img), params, None if mask is None else np.ascontiguousarray(mask.T))
        pts = replace(pts, u=pts.v, v=pts.u, normal=pts.normal[:, ::-1].copy(), orientation="vertical")
        if len(pts):
            order = np.lexsort((pts.u, pts.v))
            pts = pts.select(order)
    else:
        pts = _extract_columns(img, params, mask)
    pts.image_size = (W, H)
    pts.channel = chan
    return pts


def _pick_orientation(img: np.ndarray, params: StripeParams, mask: np.ndarray | None) -> str:
    """"horizontal" or "vertical": the direction in which the line spans more pixels.

    A line at angle a to the image rows spans L cos(a) columns and L sin(a) rows, so comparing
    the *numbers* of columns and of rows covered by continuous coarse runs picks the per-column
    layout exactly when |a| < 45 deg (fractions of the image width/height would not: on a
    1280x1024 frame they tip at 39 deg). Short runs (chessboard X-corners, specks) do not count.
    """
    nh = _run_coverage(img, params, mask)
    nv = _run_coverage(cv2.transpose(img), params, None if mask is None else np.ascontiguousarray(mask.T))
    return "vertical" if nv > nh else "horizontal"


def _run_lengths(link: np.ndarray) -> np.ndarray:
    """Per element of a sequence, the length of its run, given ``link[i]`` = element i and i + 1
    belong together ((n - 1,) bool -> (n,) int)."""
    starts = np.concatenate([[True], ~np.asarray(link, bool)])
    lab = np.cumsum(starts) - 1
    return np.bincount(lab)[lab]


def _run_coverage(img: np.ndarray, params: StripeParams, mask: np.ndarray | None) -> int:
    """Number of columns whose coarse ridge belongs to a continuous run of >= ORIENTATION_RUN_PX
    columns (neighbouring band centres within two decimated rows)."""
    thr = params.min_contrast_dn * _dn_scale(img)
    co = _coarse(img, params, mask, second=False)
    f = _coarse_step(params, img.shape[0])
    ok = co.contrast >= thr
    link = ok[:-1] & ok[1:] & (np.abs(np.diff(co.centre)) <= 2 * f + 2)
    return int(np.count_nonzero(ok & (_run_lengths(link) >= max(ORIENTATION_RUN_PX, params.min_run_px))))


#: a line's second derivative along it is small against the one across; at the X-corners of a
#: chessboard (saddles) and on spots (blobs) both are large: rejected above this ratio
MAX_EIGEN_RATIO = 0.6
SIGMA_FIRST_PX = 2.0          #: kernel scale of the 1-D stage (and of auto mode's width measurement)
SIGMA_AUTO_RANGE = (2.0, 3.0)  #: auto sigma = clip(width + 0.5, *range)
#: runs of at least this many columns count for the automatic orientation
ORIENTATION_RUN_PX = 16
#: profile mode: neighbouring points belong to one run when they are at most this many columns
#: apart and within this distance (px, + half a pixel per skipped column) of the line through
#: the first point along the mean local direction
RUN_GAP_PX = 3
RUN_TOL_PX = 1.0
#: profile mode: points wider than max_width_px are judged by the median over this many points
WIDTH_MEDIAN_PX = 9


def _point_runs(u: np.ndarray, v: np.ndarray, nx: np.ndarray, ny: np.ndarray) -> np.ndarray:
    """Run length (points) of each profile-mode point (sorted by u, one per column): a run is a
    chain of points that continue each other along the line (see RUN_GAP_PX, RUN_TOL_PX)."""
    if u.size == 0:
        return np.zeros(0, np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(np.abs(ny) > 1e-6, -nx / ny, 0.0)  # dv/du along the line
    du = np.diff(u)
    pred = v[:-1] + 0.5 * (slope[:-1] + slope[1:]) * du
    link = (du <= RUN_GAP_PX) & (np.abs(v[1:] - pred) <= RUN_TOL_PX + 0.5 * (du - 1))
    return _run_lengths(link)


def _extract_columns(img: np.ndarray, params: StripeParams, mask: np.ndarray | None) -> StripePoints:
    """The detector for a stripe running across the image (one band per column)."""
    H, W = img.shape
    scale = _dn_scale(img)
    sat = _saturation_level(img, params)
    min_c = params.min_contrast_dn * scale
    weak_c = params.weak_contrast_dn * scale
    coarse = _coarse(img, params, mask)
    f = _coarse_step(params, H)

    cand = np.nonzero(coarse.contrast >= 0.5 * min_c)[0]
    if cand.size == 0:
        return StripePoints.empty("horizontal", (W, H))
    doubled_col = np.zeros(W, bool)
    doubled_col[cand] = (coarse.second[cand] >= 0) & (coarse.second_contrast[cand] >= np.maximum(
        params.doubled_ratio * coarse.contrast[cand], min_c))
    present = coarse.contrast >= min_c
    bands = [(cand, coarse.centre[cand])]
    if params.all_points:
        dc = cand[doubled_col[cand]]
        if dc.size:
            bands.append((dc, coarse.second[dc]))

    s1 = float(params.sigma_px) if params.sigma_px is not None else SIGMA_FIRST_PX
    k1 = gaussian_kernels(s1)
    K1 = (k1[0].size - 1) // 2
    S_max = float(np.hypot(max(s1, SIGMA_AUTO_RANGE[1]), params.max_width_px))
    L = int(np.ceil(2.0 * S_max)) + 1
    Rb = int(np.ceil(1.5 * S_max)) + 1
    K_max = int(np.ceil(3.0 * max(s1, SIGMA_AUTO_RANGE[1])))
    half = f + 1 + L + 2
    im = _Padded(img, pad_rows=half + K1 + 2 * K_max + Rb + 4, pad_cols=K_max + 1)
    stage1 = [_stage1(im, cols, centre, k1, K1, f, L, half) for cols, centre in bands]

    # kernel scale of the 2-D stage
    if params.sigma_px is not None:
        s2 = float(params.sigma_px)
    else:
        S_col = stage1[0]["S_col"]
        w_col = np.sqrt(np.maximum(S_col**2 - s1 * s1 - 1.0 / 6.0, 0.0))
        w_med = float(np.median(w_col)) if w_col.size else SIGMA_FIRST_PX
        s2 = float(np.clip(np.round((w_med + 0.5) * 4) / 4, *SIGMA_AUTO_RANGE))
    # columns whose 2-D neighbourhood (+-2 sigma) is not all stripe: a line end, a gap, the image
    # side. The across-column smoothing would average a one-sided window there (biased on a
    # slanted line), so those columns use the exact per-column 1-D estimate instead.
    reach = int(np.ceil(2.0 * s2))
    cs = np.concatenate([[0], np.cumsum(present)])
    lo = np.arange(W) - reach
    hi = np.arange(W) + reach + 1
    supported = (lo >= 0) & (hi <= W)
    supported[supported] = (cs[hi[supported]] - cs[lo[supported]]) == (2 * reach + 1)

    out = []
    for (cols, centre), st in zip(bands, stage1):
        res = _stage2(im, cols, centre, st, params, s1, s2, Rb, sat, min_c, weak_c, supported[cols])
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
    u, v, inten, width, contrast, flags, nx, ny = (a[order] for a in (u, v, inten, width, contrast, flags, nx, ny))
    n_short = 0
    if not params.all_points and params.min_run_px > 1 and u.size:
        # a laser line is a continuous ridge across many columns; X-corners of a chessboard,
        # specks and texture give fragments of a few columns: dropped
        keep = _point_runs(u, v, nx, ny) >= params.min_run_px
        n_short = int(u.size - np.count_nonzero(keep))
        u, v, inten, width, contrast, flags, nx, ny = (a[keep] for a in (u, v, inten, width, contrast, flags, nx, ny))
    pts = StripePoints(u.astype(np.float64), v.astype(np.float64), inten.astype(np.float64),
                       width.astype(np.float64), contrast.astype(np.float64), flags.astype(np.int32),
                       np.column_stack([nx, ny]).astype(np.float64), "horizontal", (W, H))
    pts.meta["sigma_px"] = s2
    pts.meta["dropped_short_runs"] = n_short
    return pts


def _stage1(im: _Padded, cols, centre, kernels, K, f, L, half) -> dict:
    """1-D stage: the strip along each column filtered along the column (exact per column):
    centre pixel (max of the smoothed profile, one Newton step), smoothed width S_col and the
    background step across the line (|left - right| / contrast of the smoothed profile)."""
    n = cols.size
    idx = np.arange(n)
    search = f + 1
    raw = im.windows(cols, centre - half - K, 2 * (half + K) + 1).astype(np.float32)  # (n, len)
    one = np.ones(1, np.float32)
    Y0, Y1, Y2 = (cv2.sepFilter2D(raw, cv2.CV_32F, k, one, borderType=cv2.BORDER_REPLICATE)[:, K: raw.shape[1] - K]
                  for k in kernels)
    i0 = np.argmax(Y0[:, half - search: half + search + 1], axis=1) + (half - search)
    y1, y2 = Y1[idx, i0], Y2[idx, i0]
    step = np.clip(np.divide(-y1, y2, out=np.zeros_like(y1), where=y2 < 0), -1.5, 1.5)
    i1 = np.clip(np.rint(i0 + step).astype(np.int64), L + 1, 2 * half - L - 1)
    S_col = _width_sigma(Y1, i1, L)
    # exact 1-D estimate along the column (used where the 2-D neighbourhood is incomplete)
    y1, y2 = Y1[idx, i1], Y2[idx, i1]
    e = np.divide(-y1, y2, out=np.full_like(y1, np.inf), where=y2 < 0)
    with np.errstate(invalid="ignore", over="ignore"):
        t1 = 2 * e / (1 + np.sqrt(1 + 4 * e * e / np.maximum(S_col, 0.5) ** 2))
    # the smoothed profile 2.5 widths either side of the centre: equal on a uniform background,
    # different where the line lies on an intensity step (a printed edge, a shadow border)
    d = np.clip(np.ceil(2.5 * np.nan_to_num(S_col, nan=1.0)).astype(np.int64), 2, L)
    ya, yb, yc = Y0[idx, i1 - d], Y0[idx, i1 + d], Y0[idx, i1]
    edge = np.abs(ya - yb) / np.maximum(yc - np.minimum(ya, yb), 1e-3)
    return {"row1": centre + (i1 - half), "S_col": S_col, "raw": raw[:, K: raw.shape[1] - K],
            "half": half, "t1": t1, "ridge1": -y2, "edge": edge}


def _stage2(im: _Padded, cols, centre, st: dict, params: StripeParams, s1: float, s: float,
            Rb: int, sat, min_c, weak_c, supported: np.ndarray):
    """2-D stage: Steger at the centre pixels (profile mode) or over the band (all points)."""
    H = im.H
    n = cols.size
    idx = np.arange(n)
    row1, S_col = st["row1"], st["S_col"]
    if params.all_points:
        n_out = 2 * Rb + 1
        rows0 = row1 - Rb
    else:
        n_out = 3
        rows0 = row1 - 1
    rx, ry, rxx, rxy, ryy = _hessian_at(im, rows0, cols, n_out, s)
    tnx, tny, nx, ny, lam = _steger(rx, ry, rxx, rxy, ryy)
    lam_along = rxx + ryy - lam  # the other eigenvalue: ~0 along a line, comparable at corners and blobs
    # stripe width along the column (stage-1 scale removed), then across the line
    w_col = np.sqrt(np.maximum(S_col**2 - s1 * s1 - 1.0 / 6.0, 0.0))[None, :]
    w_n = np.where(np.abs(ny) > 0.3, np.abs(ny) * w_col, w_col)  # steep: the column width is a poor proxy
    S_n = np.sqrt(w_n * w_n + s * s + 1.0 / 6.0)  # smoothed sigma across the line at this scale
    # Newton-step correction for a Gaussian profile of smoothed sigma S: the one-step estimate
    # is e = t / (1 - t^2 / S^2), so t = 2 e / (1 + sqrt(1 + 4 e^2 / S^2)) (removes the
    # sub-pixel-phase bias, up to 0.015 px at |t| = 0.5).
    with np.errstate(invalid="ignore", over="ignore"):
        corr = 2.0 / (1.0 + np.sqrt(1.0 + 4.0 * (tnx * tnx + tny * tny) / (S_n * S_n)))
    corr = np.where(np.isfinite(corr), corr, 1.0)
    with np.errstate(invalid="ignore"):
        tnx, tny = tnx * corr, tny * corr
    contrast = -lam * S_n * S_n
    prow_all = rows0[None, :] + np.arange(n_out)[:, None]
    ok = ((np.abs(tnx) <= 0.5) & (np.abs(tny) <= 0.5) & (lam < 0) & (contrast >= min_c) & (prow_all >= 0)
          & (prow_all < H) & (np.abs(lam_along) <= MAX_EIGEN_RATIO * np.abs(lam)))

    if params.all_points:
        m_idx, c_idx = np.nonzero(ok)
        prow = rows0[c_idx] + m_idx
        u = cols[c_idx] + tnx[m_idx, c_idx]
        v = prow + tny[m_idx, c_idx]
    else:
        ok &= np.abs(ny) >= params.min_normal
        # one point per column: the accepted candidate with the smallest offset
        dist = np.where(ok, tnx * tnx + tny * tny, np.inf)
        best = np.argmin(dist, axis=0)
        good = np.isfinite(dist[best, idx])
        c_idx = idx[good]
        m_idx = best[good]
        prow = rows0[c_idx] + m_idx
        t = tnx[m_idx, c_idx] * nx[m_idx, c_idx] + tny[m_idx, c_idx] * ny[m_idx, c_idx]  # signed offset along n
        # move along the line direction to the column: v = row + t / ny
        u = cols[c_idx].astype(np.float64)
        v = prow + t / ny[m_idx, c_idx]
        # incomplete neighbourhood (line end, gap, image side): the exact per-column estimate
        t1 = st["t1"][c_idx]
        use1 = ~supported[c_idx] & np.isfinite(t1) & (np.abs(t1) <= 1.0)
        v = np.where(use1, st["row1"][c_idx] + t1, v)
    if u.size == 0:
        return None
    nxs, nys = nx[m_idx, c_idx], ny[m_idx, c_idx]
    con = contrast[m_idx, c_idx]
    width = w_n[m_idx, c_idx] if w_n.shape[0] > 1 else w_n[0, c_idx]
    # wider than any laser line: background texture, glare. In profile mode the test uses the
    # median width of the neighbouring columns' points: a single width is noisy on a faint line
    # (a 4 px line measures 3-6 px on a chessboard), texture and glare are wide throughout.
    wref = width if params.all_points or width.size < 3 else median_filter(width, size=WIDTH_MEDIAN_PX, mode="nearest")
    wide = wref > params.max_width_px
    if wide.any():
        keep = ~wide
        u, v, prow, m_idx, c_idx, nxs, nys, con, width = (a[keep] for a in (u, v, prow, m_idx, c_idx, nxs, nys, con, width))
        if u.size == 0:
            return None
    # raw peak intensity: max of the three pixels around the centre along the column
    raw, half = st["raw"], st["half"]
    j = np.clip(half + (prow - centre[c_idx]), 1, raw.shape[1] - 2)
    trio = raw[c_idx[:, None], j[:, None] + np.array([-1, 0, 1])[None, :]]
    inten = trio.max(axis=1).astype(np.float64)
    flags = np.zeros(u.size, np.int32)
    flags |= np.where(inten >= sat, FLAG_SATURATED, 0).astype(np.int32)
    flags |= np.where(con < weak_c, FLAG_WEAK, 0).astype(np.int32)
    flags |= np.where(st["edge"][c_idx] > params.edge_ratio, FLAG_EDGE, 0).astype(np.int32)
    return cols[c_idx], u, v, inten, width, con, nxs, nys, flags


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
    ok = (hi - lo >= min_contrast_dn * _dn_scale(img)) & (sw > 0)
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
    ok = (np.abs(tnx) <= 0.5) & (np.abs(tny) <= 0.5) & (-lam * (sigma_px**2 + width_px**2) >= min_contrast_dn * _dn_scale(img))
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
