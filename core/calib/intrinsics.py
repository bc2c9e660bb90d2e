"""Camera intrinsics from views of a planar target (Zhang's method, via OpenCV).

``calibrate_intrinsics(detections)`` checks the view set (enough views, not all
fronto-parallel, one image size), solves with ``cv2.calibrateCameraExtended`` (so that the
per-parameter standard deviations come out), rejects outlier views by their reprojection
error and re-solves, and measures a held-out (k-fold cross-validation) reprojection error.
It then checks that the result is plausible (``plausibility_problems``: RMS far above what a
detector gives, undetermined or absurd focal lengths, a principal point off the image, a
distortion that folds the image, views that disagree with the fitted model) and lists what
looks wrong in ``IntrinsicsResult.problems``; ``require_plausible`` turns them into an error
(the CLI and the file writer refuse such a result unless forced).
``verify_intrinsics(camera, detections)`` reports the error of an existing calibration on new
views without re-solving the intrinsics (only each board's pose is fitted).

Units: px for image quantities, mm for the board; distortion in OpenCV's order
(k1, k2, p1, p2, k3[, k4, k5, k6]).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from core.calib.circle_bias import CIRCLE_KINDS, circle_centre_bias_px
from core.calib.coverage import CoverageMap, estimate_board_pose, guess_focal_px, nominal_K, tilt_of
from core.calib.detect import Detection
from core.camera import CameraModel, T_from_rvec_tvec
from core.errors import CalibrationError, InputError
from core.progress import Progress, report

MIN_VIEWS = 3
#: Fewer used views than this make a result implausible (refused unless forced): with 3
#: views the principal point and k2 are barely determined (a 3-view solve on the simulator
#: was off by 2.2 px in cx, 3.4 of its own sigma, and 70 % in k2 while its RMS looked fine).
#: 4 views still pass (with the "Only 4 views" warning); 5 would be stricter, see docs.
MIN_PLAUSIBLE_VIEWS = 4
RECOMMENDED_VIEWS = 10
#: Smallest largest-tilt (deg) of a set before it is called fronto-parallel.
MIN_TILT_DEG = 8.0

#: RMS reprojection error (px) above which a result is refused: about 10x what the detectors
#: give on sharp views (0.02-0.15 px), scaled up for images larger than 2000 px diagonal.
RMS_LIMIT_PX = 1.5
#: Plausible focal length range as a multiple of the larger image side: a horizontal field of
#: view from about 2.5 deg (f = 23 x width) to about 150 deg (f = 0.15 x width).
FOCAL_RANGE_REL = (0.15, 23.0)
#: Plausible fx / fy (square pixels = 1; resampled video up to 2).
ASPECT_RANGE = (0.5, 2.0)
#: Relative 1-sigma of the focal length above which the camera is called undetermined.
MAX_FOCAL_REL_STD = 0.05
#: 1-sigma of the principal point above which it is called undetermined (fraction of the image side).
MAX_PP_REL_STD = 0.10
#: A distortion coefficient whose |value| is below this many sigma is "not determined".
DETERMINED_SIGMA = 2.0

#: Circle grids: at most this many bias-correction passes (re-solves), stopping when the bias
#: estimate changes by less than ``BIAS_TOL_PX`` between passes (see ``core.calib.circle_bias``).
MAX_BIAS_PASSES = 5
BIAS_TOL_PX = 1e-3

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

#: Highest-order terms of a model (checked for being determined) and the model without them.
_HIGH_ORDER: dict[str, tuple[tuple[str, ...], str]] = {
    "standard": (("k3",), "radial2-tangential"),
    "rational": (("k4", "k5", "k6"), "standard"),
    "radial2": (("k2",), "radial1"),
}

#: Order of cv2.calibrateCameraExtended's stdDeviationsIntrinsics.
_STD_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6",
              "s1", "s2", "s3", "s4", "tau_x", "tau_y")

_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


def resolve_model(model: str, n_views: int) -> str:
    """``auto`` -> "radial2" below 10 views (k3 and tangential terms fixed), else "standard"
    (``calibrate_intrinsics`` then drops k3 when the views do not determine it)."""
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
        problems: what makes the result implausible (empty = plausible); see
            ``plausibility_problems``. A result with problems must not be saved unless forced.
        n_images: views given (readable or not); n_detected: views with the target found.
        model_note: why ``auto`` chose the model (empty otherwise).
        circle_bias_max_px: circle grids solved with ``target``: the largest perspective bias
            (px) subtracted from a detected circle centre (0 otherwise).
        circle_bias_passes: how many bias-corrected re-solves were run (0: no correction).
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
    problems: list[str] = field(default_factory=list)
    n_images: int = 0
    n_detected: int = 0
    model_note: str = ""
    circle_bias_max_px: float = 0.0
    circle_bias_passes: int = 0

    @property
    def plausible(self) -> bool:
        return not self.problems

    @property
    def not_detected(self) -> list[ViewResult]:
        """Views in which the target was not found (or the file could not be read)."""
        return [v for v in self.views if not v.used and v.T_cam_board is None]

    @property
    def outliers(self) -> list[ViewResult]:
        """Detected views left out of the solve (automatic outlier rejection)."""
        return [v for v in self.views if not v.used and v.T_cam_board is not None]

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
        lines = [f"NOT PLAUSIBLE: {p}" for p in self.problems[:-1]] + self.problems[-1:]  # the last: the cause
        lines += [
            f"views used: {len(self.used)} of {len(self.views)}; distortion model: {self.model}"
            + (f" ({self.model_note})" if self.model_note else ""),
            f"RMS reprojection error: {self.rms_px:.3f} px"
            + (f"; held-out ({self.holdout_folds}-fold): {self.holdout_rms_px:.3f} px" if self.holdout_rms_px is not None else ""),
            f"fx {K[0, 0]:.2f} +- {sd.get('fx', 0):.2f} px, fy {K[1, 1]:.2f} +- {sd.get('fy', 0):.2f} px",
            f"cx {K[0, 2]:.2f} +- {sd.get('cx', 0):.2f} px, cy {K[1, 2]:.2f} +- {sd.get('cy', 0):.2f} px",
            "distortion: " + ", ".join(f"{n} {v:.5g}" for n, v in zip(("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"), d)),
            f"corner coverage of the image: {self.coverage_fraction:.0%}; largest board tilt: {self.max_tilt_deg:.0f} deg",
        ]
        if self.circle_bias_passes:
            lines.append(f"circle centres corrected for the perspective bias of round dots (largest "
                         f"{self.circle_bias_max_px:.2f} px, {self.circle_bias_passes} re-solve"
                         f"{'s' if self.circle_bias_passes > 1 else ''})")
        for v in self.not_detected:
            lines.append(f"not detected: {v.name}: {v.reason}")
        for v in self.outliers:
            lines.append(f"rejected {v.name}: {v.reason}")
        lines += [f"warning: {w}" for w in self.warnings if w not in self.problems]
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


#: Single-point rejection: a corner is dropped when its residual exceeds POINT_OUTLIER_SIGMA x the
#: set's noise (sigma from the median residual, Rayleigh) and POINT_OUTLIER_FLOOR_PX; a view keeps
#: at least 75 % of its points (a view worse than that is left to the view-level rejection).
POINT_OUTLIER_SIGMA, POINT_OUTLIER_FLOOR_PX, POINT_KEEP_FRACTION = 6.0, 0.1, 0.75
#: ... and it must exceed this many times the median residual of its own view.
POINT_OUTLIER_IN_VIEW = 3.0


def drop_outlier_points(dets: list[Detection], size: tuple[int, int], flags: int,
                        rounds: int = 4) -> tuple[list[Detection], str]:
    """Drop single corners that do not fit a first solve (a laser line or a glint the detector's
    screen missed pulls a corner 0.4-2 px while the rest fit to ~0.01 px), re-solving between
    rounds. Returns the detections (copies with fewer points where some were dropped, their
    ``note`` extended) and a technician-readable warning ("" when nothing was dropped)."""
    dropped: dict[str, int] = {}
    thr = float("nan")
    for _ in range(rounds):
        _rms, K, dist, rvecs, tvecs, *_rest = _solve(dets, size, flags)
        res = [np.linalg.norm(_residuals(d, K, dist, rvecs[k], tvecs[k]), axis=1) for k, d in enumerate(dets)]
        sigma = float(np.median(np.concatenate(res))) / 1.1774      # median of a 2-D Gaussian's norm
        thr = max(POINT_OUTLIER_SIGMA * sigma, POINT_OUTLIER_FLOOR_PX)
        changed = False
        out = []
        for d, r in zip(dets, res):
            # The view's own pose absorbs part of its bad points and lifts its good ones, so a
            # point must also stand out within its view; the next round (re-solved without the
            # worst) finds the rest.
            bad = (r > thr) & (r > POINT_OUTLIER_IN_VIEW * float(np.median(r)))
            if bad.any() and (~bad).sum() >= max(4, POINT_KEEP_FRACTION * len(r)):
                n = int(bad.sum())
                dropped[d.name] = dropped.get(d.name, 0) + n
                msg = f"{n} corner(s) off the fitted model by more than {thr:.2f} px dropped"
                d = replace(d, image_points=d.image_points[~bad], object_points=d.object_points[~bad],
                            point_ids=d.point_ids[~bad], note=(d.note + "; " if d.note else "") + msg)
                changed = True
            out.append(d)
        dets = out
        if not changed:
            break
    if not dropped:
        return dets, ""
    names = ", ".join(f"{k or '?'} ({v})" for k, v in sorted(dropped.items()))
    return dets, (f"{sum(dropped.values())} single corners did not fit the model (residual above {thr:.2f} px) and "
                  f"were dropped: {names}. A laser line, a reflection or a damaged print near them is the usual "
                  "cause; switch the laser off for camera calibration.")


def _solve_rejecting(good: list[Detection], size: tuple[int, int], flags: int, reject_outliers: bool,
                     outlier_floor_px: float, max_reject_fraction: float, min_views: int,
                     progress: Progress | None, p0: float, p1: float):
    """Solve, then drop the worst view while it is an outlier and re-solve (see
    ``calibrate_intrinsics``). Returns (active indices, {index: reason}, solution)."""
    rejected: dict[int, str] = {}
    active = list(range(len(good)))
    report(progress, p0, f"solving {len(active)} views")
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
            report(progress, p0 + (p1 - p0) * len(rejected) / max(1, max_drop),
                   f"re-solving without {good[idx].name or idx}")
            sol = _solve([good[i] for i in active], size, flags)
    return active, rejected, sol


def _circle_biases(dets: list[Detection], active: list[int], sol, radius_mm: float) -> list[np.ndarray]:
    """Perspective bias (N_i, 2) px of every view's circle centres under the solution ``sol``
    (used views: their solved pose; the others: a PnP pose with the solved intrinsics)."""
    K, dist, rvecs, tvecs = sol[1], sol[2], sol[3], sol[4]
    pose = {i: (rvecs[k], tvecs[k]) for k, i in enumerate(active)}
    out = []
    for i, d in enumerate(dets):
        if i in pose:
            rv, tv = pose[i]
        else:
            _ok, rv, tv = cv2.solvePnP(np.asarray(d.object_points, float), np.asarray(d.image_points, float), K, dist)
        out.append(circle_centre_bias_px(K, dist, T_from_rvec_tvec(rv, tv), d.object_points, radius_mm))
    return out


def _std_dict(std_int: np.ndarray, model: str, fix_principal_point: bool) -> dict[str, float]:
    names = ("fx", "fy", "cx", "cy") + DISTORTION_MODELS[model][1]
    std = {n: float(std_int[_STD_NAMES.index(n)]) for n in names if _STD_NAMES.index(n) < len(std_int)}
    if fix_principal_point:
        std.pop("cx", None), std.pop("cy", None)
    return std


_DIST_NAMES = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")


def undetermined_terms(model: str, dist: np.ndarray, std: dict[str, float],
                       n_sigma: float = DETERMINED_SIGMA) -> list[tuple[str, float, float]]:
    """High-order distortion terms of ``model`` that the views do not determine:
    (name, value, 1-sigma) for each term with |value| < ``n_sigma`` x sigma (or sigma not finite)."""
    terms, _simpler = _HIGH_ORDER.get(model, ((), ""))
    out = []
    d = np.asarray(dist, float).ravel()
    for name in terms:
        i = _DIST_NAMES.index(name)
        val = float(d[i]) if i < len(d) else 0.0
        sd = float(std.get(name, float("nan")))
        if not np.isfinite(sd) or abs(val) < n_sigma * sd:
            out.append((name, val, sd))
    return out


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
    rms_limit_px: float | None = None,
    progress: Progress | None = None,
    target=None,
) -> IntrinsicsResult:
    """Solve the intrinsics from detected views (see the module docstring).

    Args:
        detections: one Detection per view (failed ones are listed as not detected).
        model: a ``DISTORTION_MODELS`` name or "auto": radial2 below 10 views; from 10 views
            standard, or radial2-tangential when k3 is not determined (|k3| < 2 sigma).
        reject_outliers: drop views whose RMS exceeds max(2.5 x median, median + 4 MAD,
            ``outlier_floor_px``), worst first, re-solving after each, at most
            ``max_reject_fraction`` of the views and never below ``min_views``.
        holdout: compute the k-fold held-out RMS (each fold: solve without it, fit only the
            board poses of the held-out views, measure their reprojection error).
        rms_limit_px: RMS (px) above which the result is implausible; default
            ``RMS_LIMIT_PX`` x max(1, image diagonal / 2000 px).
        target: the ``calibration_targets.spec.TargetSpec`` the views show (optional). For circle
            grids ("circles", "acircles") the detected blob centres are corrected for the
            perspective bias of circular dots (``core.calib.circle_bias``, dot radius from
            ``target.dot_diameter_mm``): after a solve, each view's bias is computed from its
            pose and the intrinsics, subtracted from the detected centres and the set re-solved
            (with the same outlier rejection and model choice), until the bias changes by less
            than ``BIAS_TOL_PX`` (2-3 passes). The views' ``image_points`` in the result are then
            the corrected centres. Without ``target`` (or for chessboards / ChArUco) nothing changes.

    The result is returned even when it is implausible: ``result.problems`` says why, and
    ``require_plausible(result)`` raises. Nothing here writes a file.
    """
    t0 = time.perf_counter()
    report(progress, 0.0, "checking the views")
    good, size = check_view_set(detections, min_views)
    requested = model
    model = resolve_model(model, len(good))
    fix_flags = (cv2.CALIB_FIX_PRINCIPAL_POINT if fix_principal_point else 0) | \
        (cv2.CALIB_FIX_ASPECT_RATIO if fix_aspect_ratio else 0)
    point_note = ""
    if reject_outliers and not (target is not None and target.kind in CIRCLE_KINDS):
        # (circle centres carry a systematic perspective bias until it is corrected below)
        report(progress, 0.02, "checking single corners")
        good, point_note = drop_outlier_points(good, size, DISTORTION_MODELS[model][0] | fix_flags)
    base_model = model

    def solve_set(dets: list[Detection], p0: float, p1: float):
        """Solve with outlier rejection and, for ``auto``, drop k3 when undetermined."""
        mdl = base_model
        flg = DISTORTION_MODELS[mdl][0] | fix_flags
        act, rej, so = _solve_rejecting(dets, size, flg, reject_outliers, outlier_floor_px,
                                        max_reject_fraction, min_views, progress, p0, p0 + 0.8 * (p1 - p0))
        note = ""
        if requested == "auto":
            if mdl == "standard":
                loose = undetermined_terms(mdl, so[2], _std_dict(so[5], mdl, fix_principal_point))
                if loose:
                    name, val, sd = loose[0]
                    note = (f"auto: {name} = {val:.3g} +- {sd:.2g} is not determined by these views, "
                            "so it is fixed at 0")
                    mdl = _HIGH_ORDER["standard"][1]
                    flg = DISTORTION_MODELS[mdl][0] | fix_flags
                    report(progress, p0 + 0.8 * (p1 - p0), f"re-solving with the {mdl} model")
                    act, rej, so = _solve_rejecting(dets, size, flg, reject_outliers, outlier_floor_px,
                                                    max_reject_fraction, min_views, progress,
                                                    p0 + 0.8 * (p1 - p0), p1)
                else:
                    k3, sd3 = float(so[2][4]), _std_dict(so[5], mdl, fix_principal_point).get("k3", float("nan"))
                    note = f"auto: k3 = {k3:.3g} +- {sd3:.2g} is determined"
            else:
                note = f"auto: below {RECOMMENDED_VIEWS} views"
        return mdl, flg, act, rej, so, note

    circle = target is not None and getattr(target, "kind", "") in CIRCLE_KINDS
    model, flags, active, rejected, sol, model_note = solve_set(good, 0.05, 0.42 if not circle else 0.2)
    bias_max_px, bias_passes = 0.0, 0
    if circle:
        # Perspective bias of the blob centres (core.calib.circle_bias): estimate it from the
        # solution, subtract it from the detected centres, re-solve, until it settles.
        raw = good
        radius = 0.5 * float(target.dot_diameter_mm)
        bias = [np.zeros((d.n_points, 2)) for d in raw]
        for k in range(MAX_BIAS_PASSES):
            new = _circle_biases(raw, active, sol, radius)
            change = max(float(np.abs(b1 - b0).max()) for b0, b1 in zip(bias, new))
            if change < BIAS_TOL_PX:
                break
            bias = new
            good = [replace(d, image_points=np.asarray(d.image_points, float) - b) for d, b in zip(raw, bias)]
            bias_passes = k + 1
            p0 = 0.2 + 0.22 * k / MAX_BIAS_PASSES
            report(progress, p0, f"correcting the circle-centre bias (pass {k + 1})")
            model, flags, active, rejected, sol, model_note = solve_set(good, p0, p0 + 0.22 / MAX_BIAS_PASSES)
        bias_max_px = max(float(np.linalg.norm(b, axis=1).max()) for b in bias)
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

    std = _std_dict(std_int, model, fix_principal_point)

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

    # Plausibility, then advice.
    n_detected = len(good)
    n_readable = sum(1 for d in detections if tuple(d.image_size) != (0, 0))
    problems = plausibility_problems(camera, rms, std, views, n_detected, len(detections), rms_limit_px,
                                     fixed_pp=fix_principal_point, n_readable=n_readable)
    cov = CoverageMap(size, K=K, dist=dist)
    for d in used_dets:
        cov.add_view(d.image_points, d.object_points)
    warnings = problems + _advice(len(used_dets), model, cov, views, std, K, dist, rms, hold_rms,
                                  requested == "auto") + ([point_note] if point_note else [])
    report(progress, 1.0, "done")
    return IntrinsicsResult(camera, model, rms, views, std, hold_rms, folds, cov.fraction_covered(), warnings, flags,
                            time.perf_counter() - t0, max((v.tilt_deg for v in views if v.used), default=0.0),
                            problems=problems, n_images=len(detections), n_detected=n_detected,
                            model_note=model_note, circle_bias_max_px=bias_max_px, circle_bias_passes=bias_passes)


# =========================================================================== plausibility
def default_rms_limit_px(size: tuple[int, int]) -> float:
    """``RMS_LIMIT_PX`` scaled up for images with a diagonal above 2000 px."""
    return RMS_LIMIT_PX * max(1.0, float(np.hypot(*size)) / 2000.0)


def _fov_deg(f_px: float, side_px: float) -> float:
    return float(np.degrees(2 * np.arctan2(side_px / 2, f_px))) if f_px > 0 else float("nan")


def _distortion_folds(camera: CameraModel) -> bool:
    """True when the radial distortion mapping r -> r_d is not increasing somewhere inside the
    image (the model would fold the image over itself: a fit gone wrong)."""
    w, h = camera.size
    K = camera.K
    d = np.zeros(8)
    dd = np.asarray(camera.dist, float).ravel()[:8]
    d[:len(dd)] = dd
    corners = np.array([[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]], float)
    rmax = float(np.max(np.hypot((corners[:, 0] - K[0, 2]) / K[0, 0], (corners[:, 1] - K[1, 2]) / K[1, 1])))
    if not np.isfinite(rmax) or rmax <= 0:
        return True
    r = np.linspace(0, rmax, 400)
    r2 = r * r
    k1, k2, _p1, _p2, k3, k4, k5, k6 = d
    num = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    den = 1 + k4 * r2 + k5 * r2 ** 2 + k6 * r2 ** 3
    rd = r * num / den
    return bool(np.any(np.diff(rd) <= 0) or np.any(den <= 0))


def plausibility_problems(camera: CameraModel, rms_px: float, std: dict[str, float], views: list[ViewResult],
                          n_detected: int, n_images: int, rms_limit_px: float | None = None,
                          fixed_pp: bool = False, n_readable: int | None = None,
                          min_views: int = MIN_PLAUSIBLE_VIEWS) -> list[str]:
    """What makes a solved calibration implausible, each with its likely cause (empty: plausible).

    Checks: RMS above ``rms_limit_px`` (the detectors give 0.02-0.3 px), used views above that
    limit (their detections disagree with the model), fx/fy/cx/cy standard deviations that are
    not finite or large (``MAX_FOCAL_REL_STD``, ``MAX_PP_REL_STD``), a focal length outside
    ``FOCAL_RANGE_REL`` x the larger image side, fx/fy outside ``ASPECT_RANGE``, a principal
    point outside the image, a radial distortion that folds the image over, a target found
    in under half of the readable images whose views fit poorly (RMS above a third of the
    limit), and fewer than ``min_views`` used views (a small set can fit well and still be
    wrong). When any
    fires, a last entry names the likely cause (the target given is not the one in the images
    when the points do not fit; too few / too similar views otherwise).
    """
    w, h = camera.size
    K = camera.K
    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    limit = default_rms_limit_px(camera.size) if rms_limit_px is None else float(rms_limit_px)
    out: list[str] = []
    misfit = False
    if not np.isfinite(rms_px) or rms_px > limit:
        out.append(f"the RMS reprojection error is {rms_px:.2f} px, far above what the detector gives on sharp "
                   f"views (0.02-0.3 px; limit {limit:.1f} px): the detected points do not fit one camera")
        misfit = True
    bad = sorted((v for v in views if v.used and not (v.rms_px <= limit)), key=lambda v: -v.rms_px)
    n_used = sum(v.used for v in views)
    if bad:
        names = ", ".join(f"{v.name or '?'} ({v.rms_px:.2f} px)" for v in bad[:6]) + (" ..." if len(bad) > 6 else "")
        out.append(f"{len(bad)} of {n_used} used views disagree with the fitted model (RMS above {limit:.1f} px): "
                   f"{names}")
        misfit = True
    readable = n_images if n_readable is None else n_readable
    if not misfit and n_detected < 0.5 * max(readable, 1) and rms_px > limit / 3:
        out.append(f"the target was found in only {n_detected} of {readable} readable images and those fit poorly "
                   f"({rms_px:.2f} px RMS, limit {limit / 3:.2f} px when most images fail): the detections are "
                   "not consistent")
        misfit = True
    undetermined = []
    for name, val, rel in (("fx", fx, MAX_FOCAL_REL_STD), ("fy", fy, MAX_FOCAL_REL_STD)):
        sd = std.get(name, float("nan"))
        if not (np.isfinite(sd) and sd <= rel * abs(val)):
            undetermined.append(f"{name} {val:.1f} +- {sd:.3g} px")
    if not fixed_pp:
        for name, val, side in (("cx", cx, w), ("cy", cy, h)):
            sd = std.get(name, float("nan"))
            if not (np.isfinite(sd) and sd <= MAX_PP_REL_STD * side):
                undetermined.append(f"{name} {val:.1f} +- {sd:.3g} px")
    if undetermined:
        out.append("the views do not determine the camera (1-sigma: " + "; ".join(undetermined) + ")")
    if n_used < min_views:
        out.append(f"only {n_used} view{'s' if n_used != 1 else ''} of the board {'were' if n_used != 1 else 'was'} "
                   f"used in the solve; at least {min_views} are needed for a trustworthy calibration (15-25 "
                   f"recommended): with so few the result can fit these views well and still be wrong elsewhere "
                   f"in the image. Capture {min_views - n_used} or more further views, the board tilted 20-45 deg "
                   "and moved around the image, and calibrate again")
    lo, hi = FOCAL_RANGE_REL
    side = max(w, h)
    for name, f, s in (("fx", fx, w), ("fy", fy, h)):
        if not (lo * side <= f <= hi * side):
            out.append(f"{name} {f:.1f} px means a field of view of {_fov_deg(f, s):.1f} deg over {s} px, "
                       f"implausible for a lens (expected {lo:g}-{hi:g} x {side} px)")
    aspect = fx / fy if fy > 0 else float("inf")
    if not (ASPECT_RANGE[0] <= aspect <= ASPECT_RANGE[1]):
        out.append(f"fx / fy = {aspect:.2f}: the pixels would be {max(aspect, 1 / aspect):.1f} times longer one "
                   f"way than the other (expected {ASPECT_RANGE[0]:g}-{ASPECT_RANGE[1]:g})")
    if not (0 <= cx <= w - 1 and 0 <= cy <= h - 1):
        out.append(f"the principal point ({cx:.0f}, {cy:.0f}) px lies outside the {w}x{h} image")
    if _distortion_folds(camera):
        out.append("the fitted distortion folds the image over itself (the radial mapping is not monotonic "
                   "inside the image)")
    if out:
        found = f"the target was found in {n_detected} of {n_images} images"
        if misfit:
            cause = (f"Likely cause: the target given is not the one in the images - a wrong pattern kind (e.g. a "
                     f"symmetric circle grid for an asymmetric one) or a wrong board size, so the detector matched "
                     f"the wrong points ({found}). Check the kind, cols/rows and square size against the print.")
        else:
            cause = (f"Likely cause: too few views, views that are too similar or too little tilted, or a wrong "
                     f"target ({found}). Capture 15-25 views that fill the image, tilted 20-50 deg about both axes.")
        out.append(cause)
    return out


def require_plausible(result: IntrinsicsResult) -> IntrinsicsResult:
    """``result`` when it is plausible; raises ImplausibleCalibrationError naming the problems."""
    if result.problems:
        raise ImplausibleCalibrationError(result)
    return result


class ImplausibleCalibrationError(CalibrationError):
    """A solve that ran but whose result does not look like a real camera (``.result`` holds it)."""

    def __init__(self, result: IntrinsicsResult, extra: str = "") -> None:
        self.result = result
        text = "The calibration does not look right: " + "; ".join(result.problems[:-1] or result.problems)
        if len(result.problems) > 1:
            text += ". " + result.problems[-1]
        if extra:
            text += " " + extra
        super().__init__(text)


def _advice(n: int, model: str, cov: CoverageMap, views: list[ViewResult], std: dict, K: np.ndarray,
            dist: np.ndarray, rms: float, hold_rms: float | None, auto: bool = False) -> list[str]:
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
    loose = undetermined_terms(model, dist, std)
    if loose:
        simpler = _HIGH_ORDER[model][1]
        terms = ", ".join(f"{nm} = {v:.3g} +- {sd:.2g}" for nm, v, sd in loose)
        w.append(f"Distortion term{'s' if len(loose) > 1 else ''} {terms} (1 sigma) "
                 f"{'are' if len(loose) > 1 else 'is'} not determined by these views (|value| < "
                 f"{DETERMINED_SIGMA:g} sigma): use the simpler model (--model {simpler})"
                 + ("" if auto else " or --model auto") + ".")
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


def verify_intrinsics(camera: CameraModel, detections: list[Detection], progress: Progress | None = None,
                      target=None) -> VerifyResult:
    """Reprojection error of ``camera`` on ``detections`` without re-solving the intrinsics.

    ``target``: as in ``calibrate_intrinsics``: for circle grids the detected centres are
    corrected for the perspective bias (from the fitted pose and ``camera``; the pose is then
    re-fitted, until the bias changes by less than ``BIAS_TOL_PX``) before the error is measured.

    Raises CompatibilityError when the views' image size differs from the calibration's and
    CalibrationError, naming the views and why each failed, when no view has a detected target.
    Unreadable files (listed as failed detections of size 0 x 0) are skipped, not size-checked.
    """
    views: list[ViewResult] = []
    sq, npts, failed = 0.0, 0, 0
    for k, d in enumerate(detections):
        report(progress, k / max(1, len(detections)), f"view {k + 1}/{len(detections)}")
        if tuple(d.image_size) != (0, 0):  # (0, 0): an unreadable file, listed as a failed view
            camera.check_size(d.image_size, what=f"image {d.name}" if d.name else "image")
        if not (d.found and d.n_points >= 4):
            failed += 1
            views.append(ViewResult(d.name, False, float("nan"), d.n_points, np.zeros((0, 2)), d.image_points,
                                    d.object_points, None, 0.0, d.message or "target not detected"))
            continue
        T = estimate_board_pose(d.object_points, d.image_points, camera.K, camera.dist)
        obj, img = np.asarray(d.object_points, float), np.asarray(d.image_points, float)
        if T is None:
            ok, rv, tv = cv2.solvePnP(obj, img, camera.K, camera.dist)
        else:
            rv, _ = cv2.Rodrigues(np.ascontiguousarray(T[:3, :3]))
            ok, rv, tv = cv2.solvePnP(obj, img, camera.K, camera.dist, rv, T[:3, 3].copy(), useExtrinsicGuess=True)
        if target is not None and getattr(target, "kind", "") in CIRCLE_KINDS:
            raw, bias = img, np.zeros_like(img)
            for _k in range(MAX_BIAS_PASSES):
                new = circle_centre_bias_px(camera.K, camera.dist, T_from_rvec_tvec(rv, tv), obj,
                                            0.5 * float(target.dot_diameter_mm))
                if float(np.abs(new - bias).max()) < BIAS_TOL_PX:
                    break
                bias = new
                img = raw - bias
                ok, rv, tv = cv2.solvePnP(obj, img, camera.K, camera.dist, rv, tv, useExtrinsicGuess=True)
            d = replace(d, image_points=img)
        res = _residuals(d, camera.K, camera.dist, rv, tv)
        Tv = T_from_rvec_tvec(rv, tv)
        r = float(np.sqrt((res ** 2).sum(axis=1).mean()))
        views.append(ViewResult(d.name, True, r, d.n_points, res, np.asarray(d.image_points, float),
                                np.asarray(d.object_points, float), Tv, tilt_of(Tv)[0]))
        sq += float((res ** 2).sum())
        npts += len(res)
    if npts == 0:
        listed = [f"{v.name or f'view {i + 1}'}: {v.reason.rstrip('. ')}" for i, v in enumerate(views)]
        raise CalibrationError(
            f"The target was not found in any of the {len(detections)} verification views; nothing to verify. "
            "Not detected: " + "; ".join(listed[:6]) + (" ..." if len(listed) > 6 else "") + ".")
    report(progress, 1.0, "done")
    return VerifyResult(float(np.sqrt(sq / npts)), views, len(detections), failed)
