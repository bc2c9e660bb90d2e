"""Dot-matrix detection: sub-pixel dot centroids, the red origin by colour, grid indexing.

Pipeline for one image (``detect_plane``):

1. ``detect_dots``: dark blobs on a bright sheet. The blue+green mean is used (the red origin
   is dark there too); it is divided by a local paper-white estimate (grey closing, so uneven
   light and vignetting cancel), giving a "darkness" 0 (paper) .. 1 (black). Blobs are the
   8-connected regions with darkness > ``support_level``, kept when their peak darkness
   exceeds ``peak_level``, their area is within 0.55-1.8 x the median dot area, they are
   symmetric (centroid near the bounding-box centre: a dot cut by an occluding edge is
   dropped rather than used with a biased centroid) and they do not touch the border. The
   centroid is the darkness-weighted mean (weights darkness - support_level, so the weight
   goes to 0 at the blob edge), sub-pixel, (u, v) = (column, row) px.
2. Red origin: per blob, the weighted mean of R/R_paper - (B+G)/(B+G)_paper ("redness"); black
   dots give ~0, the red dot ~0.6. It must be the unique blob above ``origin_min_redness``
   with the runner-up below half of it; otherwise the plane is flagged (never guessed).
3. ``index_grid``: growth from the origin. Lattice steps are estimated from the blobs'
   nearest-neighbour vectors (+a = towards image left, +b = towards image up: the paper's "left
   of" / "above" the red dot, for upright cameras). Waves then predict every unassigned cell
   next to assigned ones by local linear extrapolation (2 p(c-d) - p(c-2d)) and parallelograms
   (p(c-d1) + p(c-d2) - p(c-d1-d2)), which follow perspective and distortion, and accept the
   nearest unassigned blob within ``match_tol`` of a cell spacing. Missing dots leave holes
   that are reached from other sides.
4. Consistency (``never silently misindexed``): a robust cubic polynomial (a, b) -> (u, v) is
   fitted to the indexed dots; dots off it by more than ``trim_tol`` spacings are removed
   (trimmed) and counted. The plane is refused when more than ``max_trim_fraction`` of its
   dots had to be trimmed, when the origin is off the model, or when indices fall outside the
   printed grid. Coverage = indexed dots / printed dots whose modelled position is inside the
   image; below ``partial_coverage`` the plane is flagged "partial" (used), below
   ``min_coverage`` it is refused.
5. ``check_plane_sequence``: across the stage planes the same dot moves smoothly, so a
   plane indexed one column off (a wrong origin) stands out against its neighbours' linear
   prediction; such planes are refused, worst first.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from core.errors import InputError


@dataclass
class PlaneDots:
    """Indexed dots of one camera on one plane: ``index`` (M, 2) int (a, b), ``uv`` (M, 2) px."""

    index: np.ndarray
    uv: np.ndarray

    def __post_init__(self) -> None:
        self.index = np.asarray(self.index, int).reshape(-1, 2)
        self.uv = np.asarray(self.uv, float).reshape(-1, 2)
        if len(self.index) != len(self.uv):
            raise InputError("PlaneDots: index and uv must have the same length.")


@dataclass(frozen=True)
class DotParams:
    """Tunable thresholds of the dot detector (defaults suit 8-30 px dots)."""

    max_dot_px: int = 41          #: closing kernel (px), > 2 dot diameters, < the gap between dot rows x 3
    support_level: float = 0.12   #: darkness of a blob's support
    peak_level: float = 0.35      #: darkness a real dot reaches at its centre
    min_area_px: int = 6
    min_area_ratio: float = 0.55  #: blob area vs the median dot area (cut dots are smaller)
    max_area_ratio: float = 1.8   #: merged blobs are larger
    max_asymmetry: float = 0.1    #: centroid offset from the bounding-box centre / box size
    origin_min_redness: float = 0.25
    match_tol: float = 0.3        #: growth: accept a blob within this fraction of a cell spacing
    trim_tol: float = 0.25        #: consistency: trim dots off the grid model by this many spacings
    max_trim_fraction: float = 0.05
    partial_coverage: float = 0.9
    min_coverage: float = 0.25


@dataclass
class Blobs:
    """Dark blobs of one image: centroids (M, 2) px, area (M,) px, peak darkness, redness."""

    uv: np.ndarray
    area_px: np.ndarray
    peak: np.ndarray
    redness: np.ndarray


@dataclass
class PlaneDetection:
    """Detection + indexing result for one image.

    Attributes:
        blobs: all blobs found.
        index: (M, 2) int (a, b) per blob; valid where ``assigned``.
        assigned: (M,) bool, blob indexed and consistent.
        origin: blob number of the red dot, or None.
        status: "ok", "partial" (used, fewer dots) or "refused".
        flags: machine-readable problems ("origin_missing", "origin_ambiguous", "partial",
            "grid_inconsistent", "index_out_of_target", "low_coverage", "greyscale", "no_dots").
        messages: the same in words, for the technician.
        coverage: indexed / expected visible dots.
        trimmed: dots removed by the consistency check.
        spacing_px: median cell spacing (px).
        model_rms_px: RMS residual of the consistency model (px).
    """

    blobs: Blobs
    index: np.ndarray
    assigned: np.ndarray
    origin: int | None
    status: str = "ok"
    flags: list = field(default_factory=list)
    messages: list = field(default_factory=list)
    coverage: float = 0.0
    trimmed: int = 0
    spacing_px: float = float("nan")
    model_rms_px: float = float("nan")
    image_size: tuple[int, int] = (0, 0)

    @property
    def usable(self) -> bool:
        return self.status != "refused"

    @property
    def n_indexed(self) -> int:
        return int(self.assigned.sum())

    def plane_dots(self) -> PlaneDots:
        """The indexed dots as ``PlaneDots`` (index (a, b), centroid uv)."""
        return PlaneDots(self.index[self.assigned], self.blobs.uv[self.assigned])

    def origin_uv(self) -> tuple[float, float] | None:
        return None if self.origin is None else tuple(float(c) for c in self.blobs.uv[self.origin])

    def summary(self) -> dict:
        return {"status": self.status, "flags": list(self.flags), "messages": list(self.messages),
                "n_blobs": int(len(self.blobs.uv)), "n_indexed": self.n_indexed,
                "coverage": round(float(self.coverage), 4), "trimmed": int(self.trimmed),
                "spacing_px": round(float(self.spacing_px), 3) if np.isfinite(self.spacing_px) else None,
                "model_rms_px": round(float(self.model_rms_px), 4) if np.isfinite(self.model_rms_px) else None,
                "origin_uv": self.origin_uv()}


# ====================================================================== 1-2. blobs
def _to_float(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    scale = 255.0 if img.dtype == np.uint8 else (65535.0 if img.dtype == np.uint16 else max(float(img.max()), 1e-9))
    return img.astype(np.float32) / np.float32(scale)


def detect_dots(image: np.ndarray, params: DotParams = DotParams()) -> Blobs:
    """Dark blobs with sub-pixel centroids and redness (see the module docstring).

    ``image``: HxW grey or HxWx3 BGR, uint8/uint16/float. Grey images give redness 0.
    """
    img = _to_float(image)
    colour = img.ndim == 3 and img.shape[2] >= 3
    gb = 0.5 * (img[..., 0] + img[..., 1]) if colour else (img if img.ndim == 2 else img[..., 0])
    k = int(params.max_dot_px) | 1
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))

    def paper(ch: np.ndarray) -> np.ndarray:
        bg = cv2.morphologyEx(ch, cv2.MORPH_CLOSE, kernel)
        return cv2.GaussianBlur(bg, (0, 0), k / 4.0) + np.float32(1e-3)

    bg_gb = paper(gb)
    dark = np.clip(1.0 - gb / bg_gb, 0.0, 1.0)
    # a near-black background (off the sheet) has no paper to compare with
    dark[bg_gb < 0.08] = 0.0
    support = (dark > params.support_level).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(support, connectivity=8)
    if n <= 1:
        z = np.zeros(0)
        return Blobs(np.zeros((0, 2)), z, z, z)
    lab = labels.ravel()
    w = np.clip(dark.ravel() - params.support_level, 0, None).astype(np.float64)
    H, W = dark.shape
    vv, uu = np.divmod(np.arange(H * W), W)
    sw = np.bincount(lab, w, n)
    su = np.bincount(lab, w * uu, n)
    sv = np.bincount(lab, w * vv, n)
    peak = np.asarray(ndimage.maximum(dark, labels, np.arange(n)), float)
    if colour:
        bg_r = paper(img[..., 2])
        red = (img[..., 2] / bg_r - gb / bg_gb).ravel()
        redness = np.bincount(lab, w * red, n) / np.maximum(sw, 1e-12)
    else:
        redness = np.zeros(n)
    area = stats[:, cv2.CC_STAT_AREA].astype(float)
    x0, y0 = stats[:, cv2.CC_STAT_LEFT], stats[:, cv2.CC_STAT_TOP]
    x1, y1 = x0 + stats[:, cv2.CC_STAT_WIDTH] - 1, y0 + stats[:, cv2.CC_STAT_HEIGHT] - 1
    keep = np.arange(n) > 0
    keep &= (peak > params.peak_level) & (area >= params.min_area_px) & (sw > 0)
    keep &= (x0 > 0) & (y0 > 0) & (x1 < W - 1) & (y1 < H - 1)
    if keep.sum() >= 5:
        med = np.median(area[keep])
        keep &= (area >= params.min_area_ratio * med) & (area <= params.max_area_ratio * med)
    with np.errstate(invalid="ignore", divide="ignore"):
        cu, cv_ = su / sw, sv / sw
    # symmetric blobs only: a dot cut by an occluding edge or merged with dirt has its centroid
    # off the centre of its bounding box (its centroid would be biased)
    bw, bh = (x1 - x0 + 1).astype(float), (y1 - y0 + 1).astype(float)
    off_u = np.abs(cu - (x0 + x1) / 2.0)
    off_v = np.abs(cv_ - (y0 + y1) / 2.0)
    keep &= (off_u <= np.maximum(0.75, params.max_asymmetry * bw)) & (off_v <= np.maximum(0.75, params.max_asymmetry * bh))
    idx = np.flatnonzero(keep)
    uv = np.column_stack([cu[idx], cv_[idx]])
    return Blobs(uv, area[idx], peak[idx], redness[idx])


def find_origin(blobs: Blobs, params: DotParams = DotParams()) -> tuple[int | None, str | None]:
    """(blob number of the red dot, None) or (None, flag) with flag "origin_missing"/"origin_ambiguous"."""
    if len(blobs.uv) == 0:
        return None, "origin_missing"
    order = np.argsort(blobs.redness)[::-1]
    best = blobs.redness[order[0]]
    if best < params.origin_min_redness:
        return None, "origin_missing"
    if len(order) > 1 and blobs.redness[order[1]] > 0.5 * best:
        return None, "origin_ambiguous"
    return int(order[0]), None


# ====================================================================== 3. indexing
def lattice_steps(uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Global lattice steps (e_a, e_b) px and the median spacing from nearest-neighbour vectors.

    e_a points to the neighbouring dot on the image left (+a), e_b to the one above (+b).
    """
    tree = cKDTree(uv)
    d, j = tree.query(uv, k=min(5, len(uv)))
    vec = (uv[j[:, 1:]] - uv[:, None, :]).reshape(-1, 2)
    dist = d[:, 1:].ravel()
    med = np.median(dist)
    vec = vec[(dist > 0.6 * med) & (dist < 1.4 * med)]
    horiz = np.abs(vec[:, 0]) >= np.abs(vec[:, 1])
    h = vec[horiz]
    h = np.where(h[:, :1] > 0, -h, h)  # point to image left (u decreasing)
    v = vec[~horiz]
    v = np.where(v[:, 1:] > 0, -v, v)  # point up (v decreasing)
    if len(h) == 0 or len(v) == 0:
        return np.array([-med, 0.0]), np.array([0.0, -med]), float(med)
    return np.median(h, axis=0), np.median(v, axis=0), float(med)


def _shift(G: np.ndarray, da: int, db: int) -> np.ndarray:
    """out[b, a] = G[b - db, a - da] (NaN outside)."""
    out = np.full_like(G, np.nan)
    NB, NA = G.shape[:2]
    sb_dst = slice(max(db, 0), NB + min(db, 0))
    sb_src = slice(max(-db, 0), NB + min(-db, 0))
    sa_dst = slice(max(da, 0), NA + min(da, 0))
    sa_src = slice(max(-da, 0), NA + min(-da, 0))
    out[sb_dst, sa_dst] = G[sb_src, sa_src]
    return out


def index_grid(uv: np.ndarray, origin: int, params: DotParams = DotParams(),
               radius: int = 80) -> tuple[np.ndarray, np.ndarray, float]:
    """Assign (a, b) to blobs by growth from the origin blob (see the module docstring).

    Returns (index (M, 2) int, assigned (M,) bool, spacing px).
    """
    M = len(uv)
    index = np.zeros((M, 2), int)
    assigned = np.zeros(M, bool)
    if M == 0:
        return index, assigned, float("nan")
    e_a, e_b, spacing = lattice_steps(uv) if M >= 3 else (np.array([-10.0, 0]), np.array([0, -10.0]), 10.0)
    n = 2 * radius + 1
    tried = np.zeros((n, n), bool)
    G = np.full((n, n, 2), np.nan)     # pixel of cell (b, a) at [b + radius, a + radius]
    owner = np.full((n, n), -1, int)
    G[radius, radius] = uv[origin]
    owner[radius, radius] = origin
    assigned[origin] = True
    tree = cKDTree(uv)
    tol = params.match_tol * min(np.linalg.norm(e_a), np.linalg.norm(e_b))
    dirs = [(1, 0), (-1, 0), (0, 1), (0, -1)]
    step_vec = {(1, 0): e_a, (-1, 0): -e_a, (0, 1): e_b, (0, -1): -e_b}
    for _wave in range(4 * n):
        known_all = np.isfinite(G[..., 0])
        kb, ka = np.nonzero(known_all)
        b0, b1 = max(kb.min() - 2, 0), min(kb.max() + 3, n)
        a0, a1 = max(ka.min() - 2, 0), min(ka.max() + 3, n)
        Gs = G[b0:b1, a0:a1]  # work on the bounding box of the known cells (+2)
        known = known_all[b0:b1, a0:a1]
        preds, counts = np.zeros_like(Gs), np.zeros(Gs.shape[:2])
        fallback = np.full_like(Gs, np.nan)
        for da, db in dirs:
            p1 = _shift(Gs, da, db)          # p(c - d)
            p2 = _shift(Gs, 2 * da, 2 * db)  # p(c - 2d)
            lin = 2 * p1 - p2
            ok = np.isfinite(lin[..., 0])
            preds[ok] += lin[ok]
            counts[ok] += 1
            fb = p1 + step_vec[(da, db)]
            take = np.isnan(fallback[..., 0]) & np.isfinite(fb[..., 0])
            fallback[take] = fb[take]
        for (da1, db1), (da2, db2) in (((1, 0), (0, 1)), ((1, 0), (0, -1)), ((-1, 0), (0, 1)), ((-1, 0), (0, -1))):
            par = _shift(Gs, da1, db1) + _shift(Gs, da2, db2) - _shift(Gs, da1 + da2, db1 + db2)
            ok = np.isfinite(par[..., 0])
            preds[ok] += par[ok]
            counts[ok] += 1
        with np.errstate(invalid="ignore", divide="ignore"):
            pred = np.where(counts[..., None] > 0, preds / np.maximum(counts, 1)[..., None], fallback)
        frontier = ~known & np.isfinite(pred[..., 0]) & ~tried[b0:b1, a0:a1]
        if not frontier.any():
            break
        fb_, fa_ = np.nonzero(frontier)
        P = pred[fb_, fa_]
        fb_, fa_ = fb_ + b0, fa_ + a0
        d, j = tree.query(P, k=1)
        ok = (d < tol) & ~assigned[j]
        # one blob claimed by several cells: keep none of them this wave
        uj, cnt = np.unique(j[ok], return_counts=True)
        if np.any(cnt > 1):
            ok &= ~np.isin(j, uj[cnt > 1])
        # cells with nothing near their prediction are not retried until a neighbour changes
        tried[fb_[~ok], fa_[~ok]] = True
        if not np.any(ok):
            break
        G[fb_[ok], fa_[ok]] = uv[j[ok]]
        owner[fb_[ok], fa_[ok]] = j[ok]
        assigned[j[ok]] = True
        # new neighbours give new predictions: let the cells around new dots be tried again
        nb = np.zeros((n, n), bool)
        nb[fb_[ok], fa_[ok]] = True
        nb = cv2.dilate(nb.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        tried &= ~nb
    bb, aa = np.nonzero(owner >= 0)
    ids = owner[bb, aa]
    index[ids, 0] = aa - radius
    index[ids, 1] = bb - radius
    return index, assigned, spacing


# ====================================================================== 4. consistency
def _poly_terms(ab: np.ndarray, degree: int = 3) -> np.ndarray:
    a, b = ab[:, 0], ab[:, 1]
    cols = [a**i * b**j for i in range(degree + 1) for j in range(degree + 1 - i)]
    return np.column_stack(cols)


def fit_grid_model(index: np.ndarray, uv: np.ndarray, trim_px: float, iterations: int = 5):
    """Robust cubic model (a, b) -> (u, v): returns (inlier mask, residual px, rms px)."""
    ab = index.astype(float)
    scale = max(np.abs(ab).max(), 1.0)
    A = _poly_terms(ab / scale)
    inl = np.ones(len(ab), bool)
    res = np.zeros(len(ab))
    for _ in range(iterations):
        if inl.sum() < A.shape[1] + 2:
            break
        coef, *_ = np.linalg.lstsq(A[inl], uv[inl], rcond=None)
        res = np.linalg.norm(A @ coef - uv, axis=1)
        new = res <= max(trim_px, 3.0 * np.median(res[inl]))
        if np.array_equal(new, inl):
            break
        inl = new
    rms = float(np.sqrt(np.mean(res[inl] ** 2))) if inl.any() else float("nan")
    return inl, res, rms, (coef if inl.sum() >= A.shape[1] + 2 else None), scale


def detect_plane(image: np.ndarray, target=None, params: DotParams = DotParams(), what: str = "image") -> PlaneDetection:
    """Detect, find the origin, index and check one image of the dot target.

    ``target``: a ``calibration_targets.dot_matrix.DotMatrixTarget`` (index range check and
    coverage); None skips those. ``what`` names the image in the messages.
    Never raises for bad content: problems are in ``status``/``flags``/``messages``.
    """
    img = np.asarray(image)
    H, W = img.shape[:2]
    blobs = detect_dots(img, params)
    M = len(blobs.uv)
    det = PlaneDetection(blobs, np.zeros((M, 2), int), np.zeros(M, bool), None, image_size=(W, H))

    def refuse(flag: str, msg: str) -> PlaneDetection:
        det.status = "refused"
        det.flags.append(flag)
        det.messages.append(msg)
        return det

    if M < 10:
        return refuse("no_dots", f"{what}: only {M} dots found; is the target in view, lit and in focus?")
    if img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 1):
        det.flags.append("greyscale")
        return refuse("origin_missing", f"{what}: the image is greyscale; the red origin dot can only be found in a colour image.")
    origin, flag = find_origin(blobs, params)
    if origin is None:
        if flag == "origin_ambiguous":
            return refuse(flag, f"{what}: more than one red dot-like blob; remove red marks near the target and re-take this plane.")
        return refuse(flag, f"{what}: the red origin dot was not found (covered, out of view or not red); "
                            "bring it into view of both cameras and re-take this plane.")
    det.origin = origin
    index, assigned, spacing = index_grid(blobs.uv, origin, params)
    det.spacing_px = spacing
    ids = np.flatnonzero(assigned)
    if len(ids) < 12:
        det.index, det.assigned = index, assigned
        return refuse("grid_inconsistent", f"{what}: only {len(ids)} dots could be indexed around the red dot.")
    inl, res, rms, coef, scale = fit_grid_model(index[ids], blobs.uv[ids], params.trim_tol * spacing)
    det.model_rms_px = rms
    trimmed = ids[~inl]
    assigned[trimmed] = False
    det.trimmed = int(len(trimmed))
    det.index, det.assigned = index, assigned
    if not inl[np.flatnonzero(ids == origin)[0]]:
        return refuse("grid_inconsistent", f"{what}: the red dot does not fit the grid around it; re-take this plane.")
    if det.trimmed > params.max_trim_fraction * len(ids):
        return refuse("grid_inconsistent",
                      f"{what}: {det.trimmed} of {len(ids)} dots did not fit a regular grid (misplaced, smeared or "
                      "a second target in view); clean the view and re-take this plane.")
    if det.trimmed:
        det.messages.append(f"{what}: {det.trimmed} inconsistent dot(s) removed.")
    if target is not None:
        ab = index[assigned]
        out = ((ab[:, 0] < target.a_min) | (ab[:, 0] > target.a_max) | (ab[:, 1] < target.b_min) | (ab[:, 1] > target.b_max))
        if out.any():
            return refuse("index_out_of_target",
                          f"{what}: {int(out.sum())} dots were indexed beyond the printed grid "
                          f"(a {target.a_min}..{target.a_max}, b {target.b_min}..{target.b_max}); "
                          "check the target definition or re-take the plane.")
        # expected visible dots: the printed grid through a homography of the indexed dots
        # (a homography extrapolates sanely into occluded parts; the cubic model would not)
        Hm, _ = cv2.findHomography(ab.astype(np.float64), blobs.uv[assigned].astype(np.float64), 0)
        if Hm is not None:
            allab = target.indices().astype(np.float64)
            q = np.column_stack([allab, np.ones(len(allab))]) @ Hm.T
            with np.errstate(divide="ignore", invalid="ignore"):
                pred = q[:, :2] / q[:, 2:3]
            m = 0.5 * spacing
            visible = (q[:, 2] > 0) & (pred[:, 0] >= m) & (pred[:, 0] <= W - 1 - m) & (pred[:, 1] >= m) & (pred[:, 1] <= H - 1 - m)
            det.coverage = min(1.0, det.n_indexed / max(int(visible.sum()), 1))
    else:
        det.coverage = 1.0
    if det.coverage < params.min_coverage:
        return refuse("low_coverage", f"{what}: only {det.coverage:.0%} of the visible grid was detected; "
                                      "remove what hides the target and re-take this plane.")
    if det.coverage < params.partial_coverage:
        det.status = "partial"
        det.flags.append("partial")
        det.messages.append(f"{what}: partial plane, {det.coverage:.0%} of the visible grid detected "
                            "(used where dots were found).")
    return det


# ====================================================================== 5. plane sequence
def check_plane_sequence(planes: list[PlaneDots], planes_y_mm, spacing_px: float, tol: float = 0.3) -> dict[int, float]:
    """Planes whose dots jump against their neighbours (a plane indexed off by whole cells).

    For each plane p, the same dots on the nearest planes are used to predict its pixels
    (linear interpolation between p-1 and p+1, extrapolation from p+1, p+2 / p-1, p-2 at
    the ends); the median prediction error over the common dots is compared with
    ``tol`` x ``spacing_px``. The worst plane above it is marked and left out, and the check
    repeats. Returns {plane: median error px} of the marked planes.
    """
    def table(d: PlaneDots) -> dict:
        return {(int(a), int(b)): uv for (a, b), uv in zip(d.index, d.uv)}

    ys = np.asarray(planes_y_mm, float)
    tabs = [table(d) for d in planes]
    bad: dict[int, float] = {}
    while True:
        good = [p for p in range(len(planes)) if p not in bad and tabs[p]]
        if len(good) < 3:
            return bad
        errs = {}
        for k, p in enumerate(good):
            if 0 < k < len(good) - 1:
                q1, q2 = good[k - 1], good[k + 1]
            elif k == 0:
                q1, q2 = good[1], good[2]
            else:
                q1, q2 = good[k - 1], good[k - 2]
            common = set(tabs[p]) & set(tabs[q1]) & set(tabs[q2])
            if len(common) < 5:
                continue
            keys = list(common)
            up = np.array([tabs[p][c] for c in keys])
            u1 = np.array([tabs[q1][c] for c in keys])
            u2 = np.array([tabs[q2][c] for c in keys])
            t = (ys[p] - ys[q1]) / (ys[q2] - ys[q1])  # interpolation (0..1) or extrapolation
            pred = u1 + t * (u2 - u1)
            errs[p] = float(np.median(np.linalg.norm(up - pred, axis=1)))
        if not errs:
            return bad
        worst = max(errs, key=errs.get)
        if errs[worst] <= tol * spacing_px:
            return bad
        bad[worst] = errs[worst]
