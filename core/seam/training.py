"""Training the seam-window classifiers (paper 003, 5.1): labelled windows -> two linear SVMs.

A *positive* window is a 64 x 128 window holding the point where the seam meets the pool at
(about) the model's anchor (32, 40) px from its top-left; everything else is *negative*: plain
plate, the seam far from the pool, the pool edge without the seam, the arc, the needle, the
same junction off-centre. The paper used 1000 positive and 1200 negative windows; so does the
default here.

Labels come from two places:
- the simulator labels its own frames (``core.sim.ktig`` ground truth ``seam_uv_px``), over
  varied gaps (0.1-0.45 mm: the three seam-width types of Fig. 12), currents, pool shapes,
  noise levels and types, and seamless plates (negatives only);
- a technician labels real frames by clicking the seam point (``windows_from_labels``).

The classifier is a linear SVM with the squared hinge loss and L2 regularisation
(L2-SVM, as LIBLINEAR's default), solved by L-BFGS (scipy), classes balanced. A held-out
split (20 % of the frames, never of their windows, so neighbouring windows of one frame do
not leak between the sets) gives the accuracies of HOG, LBP and the fused rule (Table 1).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from core.progress import Progress, report
from core.seam.denoise import denoise
from core.seam.model_file import ANCHOR_PX, SeamModel
from core.seam.noise_type import identify_noise
from core.seam.seam_roi import WIN_H, WIN_W, window_hog, window_lbp


@dataclass
class WindowSet:
    """Labelled windows: HOG (N, 3780), LBP (N, 2048), labels (N,) in {-1, +1}, frame id (N,)."""

    hog: np.ndarray
    lbp: np.ndarray
    y: np.ndarray
    group: np.ndarray

    def __len__(self) -> int:
        return len(self.y)

    @staticmethod
    def concat(sets: list["WindowSet"]) -> "WindowSet":
        sets = [s for s in sets if len(s)]
        if not sets:
            return WindowSet(np.zeros((0, 3780), np.float32), np.zeros((0, 2048), np.float32), np.zeros(0), np.zeros(0, int))
        return WindowSet(np.vstack([s.hog for s in sets]), np.vstack([s.lbp for s in sets]),
                         np.concatenate([s.y for s in sets]), np.concatenate([s.group for s in sets]))


def denoise_frame(gray: np.ndarray) -> np.ndarray:
    """The pipeline's noise-matched denoising, applied to a whole frame (training only)."""
    h, w = gray.shape
    kind = identify_noise(gray, (w // 4, h // 2, w // 2, h // 4)).kind
    return denoise(gray, kind)


def sample_windows(gray: np.ndarray, seam_uv: tuple[float, float] | None, rng: np.random.Generator,
                   n_pos: int = 10, n_neg: int = 12, group: int = 0, anchor: tuple[int, int] = ANCHOR_PX,
                   pos_jitter_px: int = 6, near_fraction: float = 0.7) -> WindowSet:
    """Positive and negative windows of one denoised grey frame.

    Positives: anchor within +/- ``pos_jitter_px`` of the seam point. Negatives: ``near_fraction``
    of them near the seam point but displaced >= 20 px sideways or >= 28 px vertically (the hard
    cases), the rest anywhere in the frame. ``seam_uv`` None = a frame without a seam (all
    negatives, ``n_pos + n_neg`` of them, near the image centre band).
    """
    H, W = gray.shape[:2]
    xy, lab = [], []

    def ok(x, y):
        return 0 <= x <= W - WIN_W and 0 <= y <= H - WIN_H

    if seam_uv is not None:
        us, vs = seam_uv
        tries = 0
        while sum(1 for v in lab if v > 0) < n_pos and tries < 50 * n_pos:
            tries += 1
            x = int(round(us - anchor[0] + rng.integers(-pos_jitter_px, pos_jitter_px + 1)))
            y = int(round(vs - anchor[1] + rng.integers(-pos_jitter_px, pos_jitter_px + 1)))
            if ok(x, y):
                xy.append((x, y)); lab.append(1)
        n_near = int(round(near_fraction * n_neg))
        tries = 0
        while len(lab) - n_pos < n_near and tries < 50 * n_neg:
            tries += 1
            dx, dy = int(rng.integers(-120, 121)), int(rng.integers(-100, 101))
            if abs(dx) < 20 and abs(dy) < 28:
                continue
            x, y = int(round(us - anchor[0] + dx)), int(round(vs - anchor[1] + dy))
            if ok(x, y):
                xy.append((x, y)); lab.append(-1)
        centre = (us, vs)
    else:
        centre = (W / 2, H / 2)
        n_neg = n_neg + n_pos
    tries = 0
    while len(lab) < (n_pos if seam_uv is not None else 0) + n_neg and tries < 50 * n_neg:
        tries += 1
        if rng.random() < 0.5:  # around the working area
            x = int(centre[0] - WIN_W / 2 + rng.integers(-250, 251))
            y = int(centre[1] - anchor[1] + rng.integers(-200, 201))
        else:
            x, y = int(rng.integers(0, W - WIN_W + 1)), int(rng.integers(0, H - WIN_H + 1))
        if not ok(x, y):
            continue
        if seam_uv is not None and abs(x + anchor[0] - seam_uv[0]) < 20 and abs(y + anchor[1] - seam_uv[1]) < 28:
            continue
        xy.append((x, y)); lab.append(-1)
    hog = np.array([window_hog(gray, x, y) for x, y in xy], np.float32).reshape(-1, 3780)
    lbp = np.array([window_lbp(gray, x, y) for x, y in xy], np.float32).reshape(-1, 2048)
    return WindowSet(hog, lbp, np.array(lab, np.float64), np.full(len(lab), group, int))


def simulated_windows(n_frames: int = 100, n_pos: int = 11, n_neg: int = 12, seed: int = 1,
                      no_seam_fraction: float = 0.1, progress: Progress | None = None) -> tuple[WindowSet, dict]:
    """Windows from ``n_frames`` simulated K-TIG frames with randomised scene settings.

    Returns (windows, generator settings for the training report).
    """
    from core.sim.ktig import KtigScene

    rng = np.random.default_rng(seed)
    sets = []
    for f in range(n_frames):
        report(progress, f / max(1, n_frames) * 0.7, f"rendering training frame {f + 1}/{n_frames}")
        seamless = rng.random() < no_seam_fraction
        scene = KtigScene(
            seed=int(rng.integers(0, 2 ** 31)), current_a=float(rng.uniform(400, 600)),
            dev_start_mm=float(rng.uniform(-2.6, 2.6)), dev_end_mm=float(rng.uniform(-2.6, 2.6)),
            gap_range_mm=(0.10, 0.45), noise_scale=float(rng.uniform(0.6, 2.0)),
            startup_mm=0.0 if rng.random() < 0.8 else 20.0, salt_pepper_probability=0.15,
            no_seam=[(0.0, 1e9)] if seamless else [],
        )
        idx = int(rng.integers(0, scene.n_frames))
        frame = scene.render(idx)
        gray = denoise_frame(frame.image)
        uv = frame.meta["truth"]["seam_uv_px"]
        sets.append(sample_windows(gray, None if uv is None else tuple(uv), rng, n_pos, n_neg, group=f))
    settings = {"generator": "core.sim.ktig", "frames": n_frames, "seed": seed, "gap_mm": [0.10, 0.45],
                "current_a": [400, 600], "deviation_mm": [-2.6, 2.6], "noise_scale": [0.6, 2.0],
                "no_seam_fraction": no_seam_fraction}
    return WindowSet.concat(sets), settings


def _one_blas_thread():
    """Context: BLAS on one thread. The solver's matrix-vector products are too small for
    OpenBLAS's threads, which on a loaded 2-core machine spin and wait instead (the training
    test took 21 s of wall and 9 s of CPU time with them, 0.9 s and 0.4 s without)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - optional: slower, same result
        from contextlib import nullcontext

        return nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def train_linear_svm(X: np.ndarray, y: np.ndarray, lam: float = 1e-3, max_iter: int = 400) -> tuple[np.ndarray, float]:
    """L2-regularised squared-hinge linear SVM (classes balanced) by L-BFGS.

    Minimises 0.5 lam |w|^2 + sum_i c_i max(0, 1 - y_i (w.x_i + b))^2 / sum_i c_i.
    Returns (w, b). BLAS runs on one thread meanwhile (``_one_blas_thread``).
    """
    with _one_blas_thread():
        return _train_linear_svm(X, y, lam, max_iter)


def _train_linear_svm(X: np.ndarray, y: np.ndarray, lam: float, max_iter: int) -> tuple[np.ndarray, float]:
    X = np.asarray(X, np.float64)
    y = np.asarray(y, np.float64)
    n, d = X.shape
    npos, nneg = max(1, (y > 0).sum()), max(1, (y < 0).sum())
    c = np.where(y > 0, 0.5 / npos, 0.5 / nneg)

    def f(theta):
        w, b = theta[:d], theta[d]
        m = 1.0 - y * (X @ w + b)
        act = m > 0
        loss = 0.5 * lam * w @ w + np.sum(c[act] * m[act] ** 2)
        g = -2.0 * c[act] * m[act] * y[act]
        gw = lam * w + X[act].T @ g
        gb = g.sum()
        return loss, np.concatenate([gw, [gb]])

    res = minimize(f, np.zeros(d + 1), jac=True, method="L-BFGS-B", options={"maxiter": max_iter})
    return res.x[:d].astype(np.float32), float(res.x[d])


def _acc(scores: np.ndarray, y: np.ndarray) -> dict:
    pred = np.where(scores > 0, 1, -1)
    tp = int(((pred > 0) & (y > 0)).sum()); tn = int(((pred < 0) & (y < 0)).sum())
    fp = int(((pred > 0) & (y < 0)).sum()); fn = int(((pred < 0) & (y > 0)).sum())
    return {"accuracy": (tp + tn) / max(1, len(y)), "precision": tp / max(1, tp + fp),
            "recall": tp / max(1, tp + fn), "tp": tp, "tn": tn, "fp": fp, "fn": fn}


def train_seam_model(windows: WindowSet, settings: dict | None = None, lam_hog: float = 1e-3, lam_lbp: float = 1e-3,
                     holdout: float = 0.2, seed: int = 0, progress: Progress | None = None) -> SeamModel:
    """Train the HOG and LBP SVMs; the report holds held-out accuracies (by frame) and counts.

    The final model is refitted on all windows after the held-out evaluation.
    """
    t0 = time.time()
    rng = np.random.default_rng(seed)
    groups = np.unique(windows.group)
    test_g = set(rng.choice(groups, max(1, int(round(holdout * len(groups)))), replace=False).tolist()) if len(groups) > 4 else set()
    test = np.array([g in test_g for g in windows.group])
    train = ~test
    report(progress, 0.72, "training the HOG SVM (held-out check)")
    evaluation = {}
    if test.any():
        wh, bh = train_linear_svm(windows.hog[train], windows.y[train], lam_hog)
        report(progress, 0.8, "training the LBP SVM (held-out check)")
        wl, bl = train_linear_svm(windows.lbp[train], windows.y[train], lam_lbp)
        sh = windows.hog[test] @ wh + bh
        sl = windows.lbp[test] @ wl + bl
        yt = windows.y[test]
        evaluation = {"hog": _acc(sh, yt), "lbp": _acc(sl, yt),
                      # window-level stand-in for the fused rule: accepted by either classifier
                      "hog_or_lbp": _acc(np.maximum(sh, sl), yt),
                      "test_windows": int(test.sum()), "test_frames": len(test_g)}
    report(progress, 0.88, "training the final HOG SVM")
    wh, bh = train_linear_svm(windows.hog, windows.y, lam_hog)
    report(progress, 0.95, "training the final LBP SVM")
    wl, bl = train_linear_svm(windows.lbp, windows.y, lam_lbp)
    rep = {
        "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "positives": int((windows.y > 0).sum()), "negatives": int((windows.y < 0).sum()),
        "frames": int(len(groups)), "lambda": {"hog": lam_hog, "lbp": lam_lbp},
        "solver": "L2-regularised squared hinge, L-BFGS, balanced classes",
        "train_accuracy": {"hog": _acc(windows.hog @ wh + bh, windows.y)["accuracy"],
                           "lbp": _acc(windows.lbp @ wl + bl, windows.y)["accuracy"]},
        "held_out": evaluation, "data": settings or {}, "seconds": round(time.time() - t0, 1),
    }
    report(progress, 1.0, "done")
    return SeamModel(wh, bh, wl, bl, report=rep)


def windows_from_labels(images: list[np.ndarray], seam_points: list[tuple[float, float] | None], seed: int = 0,
                        n_pos: int = 10, n_neg: int = 12) -> WindowSet:
    """Windows from technician-labelled frames: ``seam_points[i]`` is the clicked seam point
    (u, v) px of ``images[i]``, or None for a frame without a seam."""
    from core.seam.arc import to_gray

    rng = np.random.default_rng(seed)
    sets = [sample_windows(denoise_frame(to_gray(img)), pt, rng, n_pos, n_neg, group=i)
            for i, (img, pt) in enumerate(zip(images, seam_points))]
    return WindowSet.concat(sets)
