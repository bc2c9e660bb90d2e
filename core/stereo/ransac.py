"""Mismatch elimination: the improved RANSAC of paper 002 section 6, vectorised.

**Pre-processing model M(P, C)** (section 6.1, Eq. 20-23). For every putative pair
(x_i, y_i) <-> (x_j, y_j) the slope k_i = (y_j - y_i) / (x_j - x_i) and the length
d_i = sqrt((x_j - x_i)^2 + (y_j - y_i)^2) of its displacement; k = median of all k_i,
d = median of the smallest ``top_fraction`` (80 %) of the d_i; a pair is kept (data set Q) when
|k_i - k| <= dk (0.9) and |d_i - d| <= dd (13 px). The criterion assumes the true
displacements share one direction and a similar length, which holds for the paper's images;
Weldscope applies it to displacements measured after the reference-plane pre-warp (see
``core.stereo.pipeline``), where they are the height parallax along the epipolar direction.
Two guards the paper does not need: displacements shorter than ``min_len_px`` have no defined
direction and pass the slope test; vertical displacements (x_j = x_i) have an infinite slope
and fail it unless the median is infinite too.

**Pre-test model** (section 6.2, Eq. 24-26). Sample n pairs from Q; estimate the model from
m of them (m = 4 for the paper's homography T of Eq. 24-25); test the other n - m: when every
one has an error below t_p (0.6 px; Eq. 26 is the transfer error, summed in the paper, tested
per pair here as step (4) says "if the E_s values of all n - m pairs were less than t_p"), the
model goes to the usual verification on all of Q, else it is dropped without verification.
This is the T(d,d) pre-test of Chum & Matas with d = n - m.

**Verification and stopping.** A verified model's inliers are the pairs of Q within
``threshold`` px; the best model (most inliers, then least error) wins; the number of samples
needed for confidence p follows Eq. 27 with m_t = n, re-evaluated as the inlier rate improves,
capped at ``max_iterations`` (the paper used k' = 1500). The winner is re-fitted on its inliers
by least squares (two rounds) and the inliers re-counted.

Models (pixel coordinates, 1 = left, 2 = right):
* ``"homography"``: T with x1 ~ T x2 (Eq. 25), m = 4, error = transfer error |x1 - T x2| (Eq. 26).
  Exact only for a planar scene.
* ``"fundamental"``: x2^T F x1 = 0, m = 8 (normalised 8-point), error = Sampson distance. The
  right model for a curved pool seen by two cameras.
* ``"affine"``: the affine epipolar constraint a x2 + b y2 + c x1 + d y1 + e = 0, m = 4
  (weak-perspective cameras), error = point-to-line distance.

Everything is batched: ``batch`` samples are drawn, fitted (batched SVD), pre-tested and
verified as arrays; no Python loop over samples.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

MODELS = {"homography": 4, "fundamental": 8, "affine": 4}


# ====================================================================== pre-processing model
@dataclass
class PreprocessStats:
    keep: np.ndarray            #: (M,) bool, the data set Q
    k_median: float
    d_median: float
    n_in: int
    n_kept: int


def preprocess_matches(
    p1: np.ndarray,
    p2: np.ndarray,
    dk: float = 0.9,
    dd_px: float = 13.0,
    top_fraction: float = 0.8,
    min_len_px: float = 0.0,
) -> PreprocessStats:
    """The data pre-processing model M(P, C) of Eq. 20-23 (see the module docstring).

    Args:
        p1, p2: (M, 2) pixel coordinates of the pairs (image 1, image 2).
        dk: slope tolerance Delta k (paper 0.9).
        dd_px: length tolerance Delta d in px (paper 13).
        top_fraction: share of the shortest displacements used for the median length (0.8).
        min_len_px: displacements shorter than this pass the slope test.
    """
    p1 = np.asarray(p1, float).reshape(-1, 2)
    p2 = np.asarray(p2, float).reshape(-1, 2)
    n = len(p1)
    if n == 0:
        return PreprocessStats(np.zeros(0, bool), float("nan"), float("nan"), 0, 0)
    dx = p2[:, 0] - p1[:, 0]
    dy = p2[:, 1] - p1[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        k = dy / dx                                     # Eq. 22
    d = np.hypot(dx, dy)                                # Eq. 23
    finite = np.isfinite(k)
    k_med = float(np.median(k[finite])) if finite.any() else float("inf")
    ds = np.sort(d)
    top = ds[: max(1, int(np.ceil(top_fraction * n)))]
    d_med = float(np.median(top))
    with np.errstate(invalid="ignore"):
        slope_ok = np.abs(k - k_med) <= dk
    slope_ok |= d < min_len_px
    keep = slope_ok & (np.abs(d - d_med) <= dd_px)       # Eq. 21
    return PreprocessStats(keep, k_med, d_med, n, int(keep.sum()))


# ====================================================================== models (batched)
def _normaliser(p: np.ndarray) -> np.ndarray:
    """Hartley normalisation: 3x3 T with mean 0 and mean distance sqrt(2)."""
    c = p.mean(axis=0)
    s = np.sqrt(2) / max(float(np.mean(np.linalg.norm(p - c, axis=1))), 1e-12)
    return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1.0]])


def _h(p: np.ndarray) -> np.ndarray:
    return np.concatenate([p, np.ones(p.shape[:-1] + (1,))], axis=-1)


def _null_vectors(A: np.ndarray) -> np.ndarray:
    """Right null vector (least-squares) of each matrix of a (B, r, c) stack -> (B, c).

    Minimal systems (r = c - 1) are solved with the last unknown fixed to 1 (batched LU, much
    faster than SVD); singular ones fall back to SVD. Over-determined ones use SVD.
    """
    B, r, c = A.shape
    if r == c - 1:
        out = np.empty((B, c))
        out[:, -1] = 1.0
        try:
            out[:, :-1] = np.linalg.solve(A[:, :, :-1], -A[:, :, -1:])[..., 0]
            bad = ~np.all(np.isfinite(out), axis=1) | (np.abs(out).max(axis=1) > 1e8)
        except np.linalg.LinAlgError:
            bad = np.ones(B, bool)
        if bad.any():
            _, _, vt = np.linalg.svd(A[bad], full_matrices=True)
            out[bad] = vt[:, -1, :]
        return out
    # over-determined (least squares): eigenvector of A^T A with the smallest eigenvalue (a
    # full SVD would build the r x r U matrix)
    AtA = np.transpose(A, (0, 2, 1)) @ A
    _, vecs = np.linalg.eigh(AtA)
    return vecs[:, :, 0]


def fit_models(model: str, x1: np.ndarray, x2: np.ndarray, rank2: bool | None = None) -> np.ndarray:
    """Fit ``model`` to (B, k, 2) normalised point sets -> (B, 3, 3) (affine: F_A form).

    ``rank2``: enforce det F = 0 (default only for least-squares fits, k > 8; hypotheses from
    minimal samples are scored without it, which changes their Sampson errors negligibly).
    """
    B, k = x1.shape[:2]
    X1, X2 = _h(x1), _h(x2)
    if model == "homography":  # x1 ~ T x2
        z = np.zeros((B, k, 3))
        r1 = np.concatenate([X2, z, -x1[..., :1] * X2], axis=-1)
        r2 = np.concatenate([z, X2, -x1[..., 1:2] * X2], axis=-1)
        A = np.concatenate([r1, r2], axis=1)
        return _null_vectors(A).reshape(B, 3, 3)
    if model == "fundamental":  # x2^T F x1 = 0
        A = (X2[..., :, None] * X1[..., None, :]).reshape(B, k, 9)
        F = _null_vectors(A).reshape(B, 3, 3)
        if rank2 is None:
            rank2 = k > 8
        if not rank2:
            return F
        u, s, vt = np.linalg.svd(F)
        s[:, 2] = 0.0
        return u @ (s[..., None] * vt)
    if model == "affine":  # a x2 + b y2 + c x1 + d y1 + e = 0
        A = np.concatenate([x2, x1, np.ones((B, k, 1))], axis=-1)
        f = _null_vectors(A)
        F = np.zeros((B, 3, 3))
        F[:, 2, 0], F[:, 2, 1], F[:, 0, 2], F[:, 1, 2], F[:, 2, 2] = f[:, 2], f[:, 3], f[:, 0], f[:, 1], f[:, 4]
        return F
    raise ValueError(f"unknown model {model!r}; known: {', '.join(MODELS)}")


def denormalise(model: str, M: np.ndarray, T1: np.ndarray, T2: np.ndarray) -> np.ndarray:
    """Models fitted in normalised coordinates -> pixel coordinates."""
    if model == "homography":  # x1n = T1 x1, x2n = T2 x2, x1n ~ Mn x2n -> x1 ~ T1^-1 Mn T2 x2
        return np.linalg.inv(T1)[None] @ M @ T2[None]
    return T2.T[None] @ M @ T1[None]  # x2^T (T2^T Mn T1) x1


def model_errors(model: str, M: np.ndarray, p1: np.ndarray, p2: np.ndarray) -> np.ndarray:
    """Errors (B, N) px of pixel-coordinate models M (B, 3, 3) on the pairs p1, p2 (N, 2)."""
    X1, X2 = _h(p1), _h(p2)
    Mt = np.ascontiguousarray(np.transpose(M, (0, 2, 1)))
    if model == "homography":
        q = X2[None] @ Mt                         # (B, N, 3)
        with np.errstate(divide="ignore", invalid="ignore"):
            dx = q[..., 0] / q[..., 2] - p1[None, :, 0]
            dy = q[..., 1] / q[..., 2] - p1[None, :, 1]
        e = np.sqrt(dx * dx + dy * dy)
        return np.where(np.isfinite(e), e, np.inf)
    Fx1 = X1[None] @ Mt                           # epipolar lines in image 2 (B, N, 3)
    Ftx2 = X2[None] @ M                           # epipolar lines in image 1
    num = (Fx1 * X2[None]).sum(-1)
    if model == "fundamental":
        den = Fx1[..., 0] ** 2 + Fx1[..., 1] ** 2 + Ftx2[..., 0] ** 2 + Ftx2[..., 1] ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            e = np.abs(num) / np.sqrt(den)
    else:  # affine: distance in the joint (x2, y2, x1, y1) space
        a, b, c, d = M[:, 0, 2], M[:, 1, 2], M[:, 2, 0], M[:, 2, 1]
        den = np.sqrt(a**2 + b**2 + c**2 + d**2)[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            e = np.abs(num) / den
    return np.where(np.isfinite(e), e, np.inf)


# ====================================================================== RANSAC
@dataclass
class RansacResult:
    """Outcome of a RANSAC run on M putative pairs.

    Attributes:
        inliers: (M,) bool over the input pairs.
        model: 3x3 model in pixel coordinates (None when nothing was found).
        model_name: "homography" | "fundamental" | "affine" | "opencv:<method>".
        iterations: samples drawn (k or k').
        pretest_passed: samples whose model passed the pre-test (were verified).
        n_q: size of the data set after pre-processing (Q), M without it.
        seconds: wall time of the whole call (pre-processing included).
        stats: extra figures (pre-processing medians, required iterations ...).
    """

    inliers: np.ndarray
    model: np.ndarray | None
    model_name: str
    iterations: int
    pretest_passed: int
    n_q: int
    seconds: float
    stats: dict = field(default_factory=dict)

    @property
    def n_inliers(self) -> int:
        return int(self.inliers.sum())


def _required_iterations(inlier_rate: float, sample: int, confidence: float) -> float:
    """Eq. 27 solved for k: samples for ``confidence`` of one all-inlier sample."""
    w = min(max(inlier_rate, 1e-9), 1.0)
    pw = w**sample
    if pw >= 1.0 - 1e-12:
        return 1.0
    return float(np.log(1.0 - confidence) / np.log(1.0 - pw))


def _sample(rng: np.random.Generator, n_pool: int, size: int, batch: int) -> np.ndarray:
    """(batch, size) indices into range(n_pool), distinct within each row."""
    if size * 4 >= n_pool:
        keys = rng.random((batch, n_pool))
        return np.argpartition(keys, size - 1, axis=1)[:, :size]
    idx = rng.integers(0, n_pool, (batch, size))
    for _ in range(8):
        s = np.sort(idx, axis=1)
        dup = np.any(s[:, 1:] == s[:, :-1], axis=1)
        if not dup.any():
            break
        idx[dup] = rng.integers(0, n_pool, (int(dup.sum()), size))
    else:
        s = np.sort(idx, axis=1)
        idx = idx[~np.any(s[:, 1:] == s[:, :-1], axis=1)]
    return idx


def pretested_ransac(
    p1: np.ndarray,
    p2: np.ndarray,
    model: str = "fundamental",
    threshold_px: float = 1.0,
    pretest: bool = True,
    n_sample: int | None = None,
    t_p_px: float = 0.6,
    confidence: float = 0.99,
    max_iterations: int = 1500,
    batch: int = 128,
    q_mask: np.ndarray | None = None,
    seed: int = 0,
    refine_rounds: int = 2,
) -> RansacResult:
    """RANSAC with the pre-test model of section 6.2 on the pairs p1 (image 1) / p2 (image 2).

    Args:
        model: "homography" (paper, m = 4), "fundamental" (m = 8) or "affine" (m = 4).
        threshold_px: verification threshold (px).
        pretest: False gives the traditional RANSAC (every sample verified, sample size m).
        n_sample: n of the pre-test (default m + 2); the n - m extra pairs are tested with t_p.
        t_p_px: pre-test threshold (px; paper 0.6).
        q_mask: (M,) the data set Q from ``preprocess_matches`` (default: all pairs).
        max_iterations: cap on the samples (paper k' = 1500).
    """
    t0 = time.perf_counter()
    p1 = np.asarray(p1, float).reshape(-1, 2)
    p2 = np.asarray(p2, float).reshape(-1, 2)
    M = len(p1)
    m = MODELS[model]
    q_idx = np.flatnonzero(q_mask) if q_mask is not None else np.arange(M)
    nq = len(q_idx)
    none = RansacResult(np.zeros(M, bool), None, model, 0, 0, nq, time.perf_counter() - t0,
                        {"reason": f"fewer than {m + 1} pairs"})
    if nq <= m:
        return none
    n = (n_sample or m + 2) if pretest else m
    n = min(n, nq)
    q1, q2 = p1[q_idx], p2[q_idx]
    T1, T2 = _normaliser(q1), _normaliser(q2)
    q1n = (_h(q1) @ T1.T)[:, :2]
    q2n = (_h(q2) @ T2.T)[:, :2]
    rng = np.random.default_rng(seed)
    best_count, best_err, best_M = 0, np.inf, None
    it = passed = 0
    need = float(max_iterations)
    while it < min(need, max_iterations):
        b = int(min(batch, max(1, min(need, max_iterations) - it)))
        idx = _sample(rng, nq, n, b)
        it += len(idx)
        Mn = fit_models(model, q1n[idx[:, :m]], q2n[idx[:, :m]])
        Mp = denormalise(model, Mn, T1, T2)
        if pretest and n > m:
            # errors of each sample's own n - m test pairs (Eq. 26, per pair < t_p)
            rest = idx[:, m:]
            e_rest = _errors_rowwise(model, Mp, q1[rest], q2[rest])
            ok = np.all(e_rest < t_p_px, axis=1)
            Mp = Mp[ok]
        passed += len(Mp)
        if len(Mp) == 0:
            continue
        e = model_errors(model, Mp, q1, q2)            # verification on all of Q
        inl = e < threshold_px
        cnt = inl.sum(axis=1)
        err = np.where(inl, e, 0).sum(axis=1)
        j = int(np.lexsort((err, -cnt))[0])
        if cnt[j] > best_count or (cnt[j] == best_count and err[j] < best_err):
            best_count, best_err, best_M = int(cnt[j]), float(err[j]), Mp[j]
            need = _required_iterations(best_count / nq, n, confidence)
    if best_M is None:
        out = none
        out.iterations, out.pretest_passed, out.seconds = it, passed, time.perf_counter() - t0
        out.stats = {"reason": "no model passed the pre-test and verification"}
        return out
    # least-squares refit on the inliers
    Mbest = best_M
    inl_q = model_errors(model, Mbest[None], q1, q2)[0] < threshold_px
    for _ in range(refine_rounds):
        if inl_q.sum() <= m:
            break
        Mn = fit_models(model, q1n[inl_q][None], q2n[inl_q][None])
        Mr = denormalise(model, Mn, T1, T2)[0]
        new = model_errors(model, Mr[None], q1, q2)[0] < threshold_px
        if new.sum() < inl_q.sum():
            break
        Mbest, inl_q = Mr, new
    inliers = np.zeros(M, bool)
    inliers[q_idx[inl_q]] = True
    return RansacResult(inliers, Mbest, model, it, passed, nq, time.perf_counter() - t0,
                        {"required_iterations": float(need), "sample_size": n})


def _errors_rowwise(model: str, M: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Errors (B, r) of model M[i] on its own pairs a[i], b[i] (B, r, 2)."""
    X1, X2 = _h(a), _h(b)
    if model == "homography":
        q = np.einsum("bij,brj->bri", M, X2)
        with np.errstate(divide="ignore", invalid="ignore"):
            e = np.linalg.norm(q[..., :2] / q[..., 2:3] - a, axis=-1)
        return np.where(np.isfinite(e), e, np.inf)
    Fx1 = np.einsum("bij,brj->bri", M, X1)
    Ftx2 = np.einsum("bji,brj->bri", M, X2)
    num = np.einsum("bri,bri->br", Fx1, X2)
    if model == "fundamental":
        den = Fx1[..., 0] ** 2 + Fx1[..., 1] ** 2 + Ftx2[..., 0] ** 2 + Ftx2[..., 1] ** 2
    else:
        den = (M[:, 0, 2] ** 2 + M[:, 1, 2] ** 2 + M[:, 2, 0] ** 2 + M[:, 2, 1] ** 2)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.abs(num) / np.sqrt(den)
    return np.where(np.isfinite(e), e, np.inf)


def improved_ransac(
    p1: np.ndarray,
    p2: np.ndarray,
    pre1: np.ndarray | None = None,
    pre2: np.ndarray | None = None,
    model: str = "fundamental",
    threshold_px: float = 1.0,
    dk: float = 0.9,
    dd_px: float = 13.0,
    top_fraction: float = 0.8,
    min_len_px: float = 0.0,
    **kwargs,
) -> RansacResult:
    """Pre-processing model (Eq. 20-23) + pre-tested RANSAC (Eq. 24-26) + verification.

    ``pre1``/``pre2`` are the coordinates the pre-processing criteria are evaluated on (default
    p1/p2; the pipeline passes the pre-warped ones); the model is fitted on p1/p2.
    """
    t0 = time.perf_counter()
    pre = preprocess_matches(p1 if pre1 is None else pre1, p2 if pre2 is None else pre2,
                             dk, dd_px, top_fraction, min_len_px)
    r = pretested_ransac(p1, p2, model, threshold_px, q_mask=pre.keep, **kwargs)
    r.seconds = time.perf_counter() - t0
    r.stats.update({"pre_k_median": pre.k_median, "pre_d_median_px": pre.d_median,
                    "pre_kept": pre.n_kept, "pre_in": pre.n_in})
    return r


#: OpenCV robust estimators measured beside the improved RANSAC.
OPENCV_METHODS = {
    "RANSAC": cv2.RANSAC,
    "USAC_DEFAULT": cv2.USAC_DEFAULT,
    "USAC_FAST": cv2.USAC_FAST,
    "USAC_ACCURATE": cv2.USAC_ACCURATE,
    "USAC_PROSAC": cv2.USAC_PROSAC,
    "USAC_MAGSAC": cv2.USAC_MAGSAC,
}


def opencv_ransac(
    p1: np.ndarray,
    p2: np.ndarray,
    method: str = "USAC_MAGSAC",
    model: str = "fundamental",
    threshold_px: float = 1.0,
    confidence: float = 0.99,
    max_iterations: int = 10000,
    order: np.ndarray | None = None,
) -> RansacResult:
    """OpenCV's estimator ``method`` (cv2.findFundamentalMat / findHomography) on the pairs.

    ``order``: for PROSAC, pairs sorted best first (e.g. by ratio-test ratio).
    """
    t0 = time.perf_counter()
    p1 = np.asarray(p1, np.float64).reshape(-1, 2)
    p2 = np.asarray(p2, np.float64).reshape(-1, 2)
    M = len(p1)
    perm = np.arange(M) if order is None else np.asarray(order)
    a, b = p1[perm], p2[perm]
    flag = OPENCV_METHODS[method]
    mask = None
    Mod = None
    if M >= (8 if model == "fundamental" else 4):
        try:
            if model == "fundamental":
                Mod, mask = cv2.findFundamentalMat(a, b, flag, threshold_px, confidence, max_iterations)
            elif model == "homography":
                Mod, mask = cv2.findHomography(b, a, flag, threshold_px, maxIters=max_iterations, confidence=confidence)
            else:
                raise ValueError("OpenCV has no affine-epipolar estimator; use 'fundamental' or 'homography'")
        except cv2.error:
            Mod, mask = None, None
    inl = np.zeros(M, bool)
    if mask is not None and Mod is not None:
        inl[perm] = mask.ravel().astype(bool)
        Mod = Mod[:3]
    return RansacResult(inl, Mod, f"opencv:{method}", 0, 0, M, time.perf_counter() - t0, {})
