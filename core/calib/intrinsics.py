"""Camera intrinsics from views of a planar target (Zhang's method, via OpenCV).

``calibrate_intrinsics(detections)`` checks the view set (enough views, not all
fronto-parallel, one image size), solves with ``cv2.calibrateCameraExtended`` (so that the
per-parameter standard deviations come out), rejects outlier views by their reprojection
error and re-solves, and measures a held-out (k-fold cross-validation) reprojection error.
``verify_intrinsics(camera, detections)`` reports the error of an existing calibration on new
views without re-solving the intrinsics (only each board's pose is fitted).

Units: px for image quantities, mm for the board; distortion in OpenCV's order
(k1, k2, p1, p2, k3[, k4, k5, k6]).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from core.calib.coverage import CoverageMap, estimate_board_pose, guess_focal_px, nominal_K, tilt_of
from core.calib.detect import Detection
from core.camera import CameraModel, T_from_rvec_tvec
from core.errors import CalibrationError, InputError
from core.progress import Progress, report

MIN_VIEWS = 3
RECOMMENDED_VIEWS = 10
#: Smallest largest-tilt (deg) of a set before it is called fronto-parallel.
MIN_TILT_DEG = 8.0

_FIX_ALL_DIST = (cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST)

#: Distortion models: name -> (OpenCV flags, estimated coefficient names, description).
DISTORTION_MODELS: dict[str, tuple[int, tuple[str, ...], str]] = {
    "none": (_FIX_ALL_DIST, (), "pinhole, no distortion"),
    "radial1": (cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST, ("k1",), "k1 only"),
    "radial2": (cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST, ("k1", "k2"), "k1, k2 (few views)"),
    "radial2-tangential": (cv2.CALIB_FIX_K3, ("k1", "k2", "p1", "p2"), "k1, k2, p1, p2"),
    "standard": (0, ("k1", "k2", "p1", "p2", "k3"), "k1, k2, p1, p2, k3 (OpenCV default)"),
    "rational": (cv2.CALIB_RATIONAL_MODEL, ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
                 "rational k1-k6 with p1, p2 (wide-angle lenses; needs many views)"),
}
MODEL_CHOICES = ("auto",) + tuple(DISTORTION_MODELS)

#: Order of cv2.calibrateCameraExtended's stdDeviationsIntrinsics.
_STD_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6",
              "s1", "s2", "s3", "s4", "tau_x", "tau_y")

_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


def resolve_model(model: str, n_views: int) -> str:
    """``auto`` -> "radial2" below 10 views (k3 and tangential terms fixed), else "standard"."""
    if model == "auto":
        return "radial2" if n_views < RECOMMENDED_VIEWS else "standard"
    if model not in DISTORTION_MODELS:
        raise InputError(f"Unknown distortion model '{model}'. Use one of: {', '.join(MODEL_CHOICES)}.")
    return model


# =========================================================================== results
@dataclass
class ViewResult:
    """One view after the solve (used or rejected)."""

    name: str
    used: bool
    rms_px: float
    n_points: int
    residuals_px: np.ndarray        # (N, 2) observed - projected
    image_points: np.ndarray        # (N, 2)
    object_points: np.ndarray       # (N, 3)
    T_cam_board: np.ndarray | None  # 4x4 mm
    tilt_deg: float = 0.0
    reason: str = ""


@dataclass
class IntrinsicsResult:
    """The calibration and the evidence that justifies it.

    Attributes:
        camera: the solved CameraModel (K px, dist, image size).
        model: distortion model name (``DISTORTION_MODELS``).
        rms_px: RMS reprojection error over all points of the used views (OpenCV's figure).
        views: every input view, used or rejected, with residuals and pose.
        std_intrinsics: 1-sigma standard deviation of each estimated parameter (px / unitless).
        holdout_rms_px: k-fold cross-validation RMS on views left out of the solve (None when
            there were too few views).
        warnings: plain advice about the set (few views, poor coverage, little tilt, ...).
        flags: the OpenCV flags used.
        solve_time_s: wall time of the whole computation.
    """

    camera: CameraModel
    model: str
    rms_px: float
    views: list[ViewResult]
    std_intrinsics: dict[str, float]
    holdout_rms_px: float | None
    holdout_folds: int
    coverage_fraction: float
    warnings: list[str]
    flags: int
    solve_time_s: float
    max_tilt_deg: float = 0.0

    @property
    def used(self) -> list[ViewResult]:
        return [v for v in self.views if v.used]

    @property
    def rejected(self) -> list[ViewResult]:
        return [v for v in self.views if not v.used]

    @property
    def per_view_rms_px(self) -> list[float]:
        return [v.rms_px for v in self.used]

    @property
    def views_used(self) -> list[str]:
        return [v.name for v in self.used]

    def summary(self) -> str:
        K, d = self.camera.K, self.camera.dist
        sd = self.std_intrinsics
        lines = [
            f"views used: {len(self.used)} of {len(self.views)}; distortion model: {self.model}",
            f"RMS reprojection error: {self.rms_px:.3f} px"
            + (f"; held-out ({self.holdout_folds}-fold): {self.holdout_rms_px:.3f} px" if self.holdout_rms_px is not None else ""),
            f"fx {K[0, 0]:.2f} +- {sd.get('fx', 0):.2f} px, fy {K[1, 1]:.2f} +- {sd.get('fy', 0):.2f} px",
            f"cx {K[0, 2]:.2f} +- {sd.get('cx', 0):.2f} px, cy {K[1, 2]:.2f} +- {sd.get('cy', 0):.2f} px",
            "distortion: " + ", ".join(f"{n} {v:.5g}" for n, v in zip(("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"), d)),
            f"corner coverage of the image: {self.coverage_fraction:.0%}; largest board tilt: {self.max_tilt_deg:.0f} deg",
        ]
        for v in self.rejected:
            lines.append(f"rejected {v.name}: {v.reason}")
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)


# =========================================================================== checks
def check_view_set(detections: list[Detection], min_views: int = MIN_VIEWS) -> tuple[list[Detection], tuple[int, int]]:
    """Usable detections and their common image size; raises with what to do when the set
    cannot be calibrated (too few views, mixed image sizes, all fronto-parallel)."""
    if not detections:
        raise CalibrationError("No views to calibrate from. Capture or load images of the target first.")
    sizes: dict[tuple[int, int], list[str]] = {}
    for i, d in enumerate(detections):
        if tuple(d.image_size) != (0, 0):  # (0, 0): an unreadable file, listed as a failed view
            sizes.setdefault(tuple(d.image_size), []).append(d.name or f"view {i + 1}")
    if len(sizes) > 1:
        parts = [f"{w}x{h} px: {', '.join(names[:4])}{' ...' if len(names) > 4 else ''}" for (w, h), names in sizes.items()]
        raise InputError(
            "The images have different sizes (" + "; ".join(parts) + "). One calibration is for one "
            "camera at one resolution: put only images of the same size in the folder."
        )
    if not sizes:
        raise CalibrationError("None of the images could be read: " + "; ".join(d.message for d in detections[:5]))
    size = next(iter(sizes))
    good = [d for d in detections if d.found and d.n_points >= 4]
    if len(good) < min_views:
        failed = [f"{d.name or '?'} ({d.message or 'too few points'})" for d in detections if not (d.found and d.n_points >= 4)]
        raise CalibrationError(
            f"The target was found in only {len(good)} of {len(detections)} views; at least {min_views} are "
            f"needed (15-25 recommended)."
            + (" Not detected: " + "; ".join(failed[:8]) + (" ..." if len(failed) > 8 else "") + "." if failed else "")
        )
    f = guess_focal_px([(d.object_points, d.image_points) for d in good], size)
    K0 = nominal_K(size, f)
    tilts = []
    for d in good:
        T = estimate_board_pose(d.object_points, d.image_points, K0)
        tilts.append(tilt_of(T)[0] if T is not None else 0.0)
    if f is None and max(tilts) < 3 * MIN_TILT_DEG or max(tilts) < MIN_TILT_DEG:
        raise CalibrationError(
            f"All {len(good)} views show the board almost square-on to the camera (largest tilt about "
            f"{max(tilts):.0f} deg): the focal length cannot be told apart from the distance. Capture views "
            "with the board tilted 20-45 deg left, right, up and down."
        )
    return good, size


# =========================================================================== solve
def _as_cv(dets: list[Detection]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    obj = [np.asarray(d.object_points, np.float32).reshape(-1, 1, 3) for d in dets]
    img = [np.asarray(d.image_points, np.float32).reshape(-1, 1, 2) for d in dets]
    return obj, img


def _solve(dets: list[Detection], size: tuple[int, int], flags: int, K0: np.ndarray | None = None,
           d0: np.ndarray | None = None):
    obj, img = _as_cv(dets)
    K = np.eye(3) if K0 is None else K0.copy()
    n_dist = 8 if flags & cv2.CALIB_RATIONAL_MODEL else 5
    dist = np.zeros(n_dist) if d0 is None else np.resize(d0, n_dist).astype(float)
    if K0 is not None:
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
    try:
        rms, K, dist, rvecs, tvecs, std_int, _std_ext, per_view = cv2.calibrateCameraExtended(
            obj, img, size, K, dist, flags=flags, criteria=_CRITERIA)
    except cv2.error as exc:
        raise CalibrationError(
            f"The solver failed on this view set ({str(exc).strip().splitlines()[-1]}). Add views with the "
            "board tilted and spread over the image."
        ) from None
    return float(rms), K, dist.ravel(), rvecs, tvecs, np.asarray(std_int).ravel(), np.asarray(per_view).ravel()


def _residuals(det: Detection, K: np.ndarray, dist: np.ndarray, rvec, tvec) -> np.ndarray:
    proj, _ = cv2.projectPoints(np.asarray(det.object_points, np.float64), rvec, tvec, K, dist)
    return np.asarray(det.image_points, float) - proj.reshape(-1, 2)


def _outlier_threshold(rms: np.ndarray, floor_px: float) -> float:
    med = float(np.median(rms))
    mad = float(np.median(np.abs(rms - med))) * 1.4826
    return max(2.5 * med, med + 4.0 * mad, floor_px)


def calibrate_intrinsics(
    detections: list[Detection],
    model: str = "auto",
    reject_outliers: bool = True,
    outlier_floor_px: float = 0.1,
    max_reject_fraction: float = 0.25,
    holdout: bool = True,
    holdout_folds: int = 5,
    min_views: int = MIN_VIEWS,
    fix_principal_point: bool = False,
    fix_aspect_ratio: bool = False,
    camera_id: str = "camera",
    progress: Progress | None = None,
) -> IntrinsicsResult:
    """Solve the intrinsics from detected views (see the module docstring).

    Args:
        detections: one Detection per view (failed ones are listed as rejected).
        model: a ``DISTORTION_MODELS`` name or "auto" (radial2 below 10 views, else standard).
        reject_outliers: drop views whose RMS exceeds max(2.5 x median, median + 4 MAD,
            ``outlier_floor_px``), worst first, re-solving after each, at most
            ``max_reject_fraction`` of the views and never below ``min_views``.
        holdout: compute the k-fold held-out RMS (each fold: solve without it, fit only the
            board poses of the held-out views, measure their reprojection error).
    """
    t0 = time.perf_counter()
    report(progress, 0.0, "checking the views")
    good, size = check_view_set(detections, min_views)
    model = resolve_model(model, len(good))
    flags = DISTORTION_MODELS[model][0]
    if fix_principal_point:
        flags |= cv2.CALIB_FIX_PRINCIPAL_POINT
    if fix_aspect_ratio:
        flags |= cv2.CALIB_FIX_ASPECT_RATIO

    rejected: dict[int, str] = {}
    active = list(range(len(good)))
    report(progress, 0.05, f"solving {len(active)} views")
    sol = _solve([good[i] for i in active], size, flags)
    if reject_outliers:
        max_drop = int(np.floor(max_reject_fraction * len(good)))
        while len(rejected) < max_drop and len(active) > min_views:
            per_view = sol[6]
            thr = _outlier_threshold(per_view, outlier_floor_px)
            worst = int(np.argmax(per_view))
            if per_view[worst] <= thr:
                break
            idx = active.pop(worst)
            rejected[idx] = (f"outlier: {per_view[worst]:.3f} px RMS vs {np.median(per_view):.3f} px median "
                             f"(limit {thr:.3f} px)")
            report(progress, 0.05 + 0.35 * len(rejected) / max(1, max_drop), f"re-solving without {good[idx].name or idx}")
            sol = _solve([good[i] for i in active], size, flags)
    rms, K, dist, rvecs, tvecs, std_int, per_view = sol
    camera = CameraModel(K, dist, size, camera_id)

    # Per-view results: used views from the solve; rejected ones get a pose fit for display.
    views: list[ViewResult] = []
    pose_of = {i: (rvecs[k], tvecs[k], per_view[k]) for k, i in enumerate(active)}
    for i, d in enumerate(good):
        if i in pose_of:
            rvec, tvec, r = pose_of[i]
        else:
            ok, rvec, tvec = cv2.solvePnP(np.asarray(d.object_points, float), np.asarray(d.image_points, float), K, dist)
            res0 = _residuals(d, K, dist, rvec, tvec)
            r = float(np.sqrt((res0 ** 2).sum(axis=1).mean()))
        res = _residuals(d, K, dist, rvec, tvec)
        T = T_from_rvec_tvec(rvec, tvec)
        views.append(ViewResult(d.name, i in pose_of, float(r), d.n_points, res, np.asarray(d.image_points, float),
                                np.asarray(d.object_points, float), T, tilt_of(T)[0], rejected.get(i, "")))
    for d in detections:
        if not (d.found and d.n_points >= 4):
            views.append(ViewResult(d.name, False, float("nan"), d.n_points, np.zeros((0, 2)), d.image_points,
                                    d.object_points, None, 0.0, d.message or "target not detected"))

    names = ("fx", "fy", "cx", "cy") + DISTORTION_MODELS[model][1]
    std = {n: float(std_int[_STD_NAMES.index(n)]) for n in names if _STD_NAMES.index(n) < len(std_int)}
    if fix_principal_point:
        std.pop("cx", None), std.pop("cy", None)

    # Held-out cross-validation.
    hold_rms, folds = None, 0
    used_dets = [good[i] for i in active]
    if holdout and len(used_dets) >= 6:
        folds = min(holdout_folds, len(used_dets))
        sq, npts = 0.0, 0
        for k in range(folds):
            report(progress, 0.45 + 0.5 * k / folds, f"held-out check {k + 1}/{folds}")
            test = used_dets[k::folds]
            train = [d for j, d in enumerate(used_dets) if j % folds != k]
            _r, Kf, df, *_ = _solve(train, size, flags, K, dist)
            for d in test:
                T = estimate_board_pose(d.object_points, d.image_points, Kf, df)
                if T is None:
                    continue
                rv, _ = cv2.Rodrigues(np.ascontiguousarray(T[:3, :3]))
                ok, rv, tv = cv2.solvePnP(np.asarray(d.object_points, float), np.asarray(d.image_points, float),
                                          Kf, df, rv, T[:3, 3].copy(), useExtrinsicGuess=True)
                res = _residuals(d, Kf, df, rv, tv)
                sq += float((res ** 2).sum())
                npts += len(res)
        hold_rms = float(np.sqrt(sq / npts)) if npts else None

    # Advice.
    cov = CoverageMap(size, K=K, dist=dist)
    for d in used_dets:
        cov.add_view(d.image_points, d.object_points)
    warnings = _advice(len(used_dets), model, cov, views, std, K, rms, hold_rms)
    report(progress, 1.0, "done")
    return IntrinsicsResult(camera, model, rms, views, std, hold_rms, folds, cov.fraction_covered(), warnings, flags,
                            time.perf_counter() - t0, max((v.tilt_deg for v in views if v.used), default=0.0))


def _advice(n: int, model: str, cov: CoverageMap, views: list[ViewResult], std: dict, K: np.ndarray,
            rms: float, hold_rms: float | None) -> list[str]:
    w: list[str] = []
    if n < RECOMMENDED_VIEWS:
        w.append(f"Only {n} views were used: the result is uncertain (see the standard deviations). "
                 "15-25 views spread over the image and tilted 20-45 deg are recommended."
                 + (" With so few views the distortion model was reduced to k1, k2." if model == "radial2" else ""))
    frac = cov.fraction_covered()
    if frac < 0.6:
        zones = cov.zone_fractions()
        from core.calib.coverage import ZONE_NAMES
        miss = [ZONE_NAMES[i][j] for i in range(3) for j in range(3) if zones[i, j] < 0.5]
        w.append(f"The board covered only {frac:.0%} of the image; distortion is extrapolated outside it. "
                 f"Add views near: {', '.join(miss)}." if miss else
                 f"The board covered only {frac:.0%} of the image.")
    max_tilt = max((v.tilt_deg for v in views if v.used), default=0.0)
    if max_tilt < 20:
        w.append(f"The board was never tilted more than {max_tilt:.0f} deg: the focal length is weakly "
                 "determined. Add views tilted 30-45 deg.")
    if std.get("fx", 0) > 0.005 * K[0, 0]:
        w.append(f"The focal length is uncertain by {std['fx'] / K[0, 0]:.1%} (1 sigma): add tilted views.")
    if rms > 1.0:
        w.append(f"RMS {rms:.2f} px is high: check the square size in the target definition, image sharpness, "
                 "and that the board is flat.")
    if hold_rms is not None and hold_rms > 2.0 * rms + 0.1:
        w.append(f"The held-out error ({hold_rms:.2f} px) is much larger than the fit ({rms:.2f} px): the model "
                 "overfits these views. Add views or choose a simpler distortion model.")
    return w


# =========================================================================== verify
@dataclass
class VerifyResult:
    """Error of a stored calibration on new views (board poses fitted, intrinsics fixed)."""

    rms_px: float
    views: list[ViewResult]
    n_views: int
    n_failed: int

    @property
    def per_view_rms_px(self) -> list[float]:
        return [v.rms_px for v in self.views if v.used]


def verify_intrinsics(camera: CameraModel, detections: list[Detection], progress: Progress | None = None) -> VerifyResult:
    """Reprojection error of ``camera`` on ``detections`` without re-solving the intrinsics.

    Raises CompatibilityError when the views' image size differs from the calibration's and
    CalibrationError when no view has a detected target.
    """
    views: list[ViewResult] = []
    sq, npts, failed = 0.0, 0, 0
    for k, d in enumerate(detections):
        report(progress, k / max(1, len(detections)), f"view {k + 1}/{len(detections)}")
        camera.check_size(d.image_size, what=f"image {d.name}" if d.name else "image")
        if not (d.found and d.n_points >= 4):
            failed += 1
            views.append(ViewResult(d.name, False, float("nan"), d.n_points, np.zeros((0, 2)), d.image_points,
                                    d.object_points, None, 0.0, d.message or "target not detected"))
            continue
        T = estimate_board_pose(d.object_points, d.image_points, camera.K, camera.dist)
        rv, _ = cv2.Rodrigues(np.ascontiguousarray(T[:3, :3]))
        ok, rv, tv = cv2.solvePnP(np.asarray(d.object_points, float), np.asarray(d.image_points, float),
                                  camera.K, camera.dist, rv, T[:3, 3].copy(), useExtrinsicGuess=True)
        res = _residuals(d, camera.K, camera.dist, rv, tv)
        Tv = T_from_rvec_tvec(rv, tv)
        r = float(np.sqrt((res ** 2).sum(axis=1).mean()))
        views.append(ViewResult(d.name, True, r, d.n_points, res, np.asarray(d.image_points, float),
                                np.asarray(d.object_points, float), Tv, tilt_of(Tv)[0]))
        sq += float((res ** 2).sum())
        npts += len(res)
    if npts == 0:
        raise CalibrationError(
            f"The target was not found in any of the {len(detections)} verification views; nothing to verify.")
    report(progress, 1.0, "done")
    return VerifyResult(float(np.sqrt(sq / npts)), views, len(detections), failed)
