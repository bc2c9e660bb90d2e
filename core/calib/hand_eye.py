"""Hand-eye calibration: where the camera sits on the robot flange (or in the cell).

Setups and unknowns (all transforms 4x4, mm, named ``T_to_from``):

``eye-in-hand``  camera on the flange, board fixed in the cell (the Weldscope sensor on the torch)
    unknown X = ``T_flange_cam``, Y = ``T_base_board``;
    chain  ``T_cam_board_i = inv(X) @ inv(T_base_flange_i) @ Y``.
``eye-to-hand``  camera fixed in the cell, board held by the flange
    unknown X = ``T_base_cam``, Y = ``T_flange_board``;
    chain  ``T_cam_board_i = inv(X) @ T_base_flange_i @ Y``.

Both are written with G_i = ``T_base_flange_i`` (eye-in-hand) or ``inv(T_base_flange_i)``
(eye-to-hand) as ``G_i @ X @ T_cam_board_i = Y``, which is the form OpenCV's
``calibrateHandEye`` solves (gripper2base = G_i, target2cam = T_cam_board_i, cam2gripper = X).

Procedure of ``calibrate_hand_eye``:
1. pose-set check (``core.calib.pose_diversity``): too few poses, too little rotation or all
   rotations about one axis are refused with a message naming the missing move;
2. board pose per view by PnP (``cv2.solvePnP``, iterative LM from IPPE);
3. OpenCV's Tsai, Park, Horaud, Andreff and Daniilidis methods as initialisers; every result is
   guarded (non-finite, non-orthonormal or wildly inconsistent -> discarded with a note);
   Y follows from each X by a chordal mean over the views;
4. joint non-linear refinement (``scipy.optimize.least_squares``) of X and Y on the
   reprojection error of all corners of all views, started from the best initialiser;
5. residuals of every candidate: reprojection RMS/max (px); and "through the board": the board
   pose implied by each view (``G_i X T_cam_board_i``) against Y, as RMS/max corner distance
   (mm) and rotation angle (deg).
The result holds every method's candidate side by side and names the best (lowest px RMS).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import least_squares

from core.calib import pose_diversity
from core.camera import CameraModel, T_from_rvec_tvec, invert_T, make_T, rvec_tvec_from_T
from core.errors import CalibrationError, InputError
from core.progress import Progress, report

SETUPS = ("eye-in-hand", "eye-to-hand")

#: OpenCV initialisers in the order they are tried.
OPENCV_METHODS: dict[str, int] = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}

#: A rotation whose |R^T R - I| or |det R - 1| exceeds this is not a rotation.
ORTHONORMAL_TOL = 1e-6
#: A candidate whose reprojection RMS exceeds this (px) is discarded as inconsistent.
MAX_CANDIDATE_RMS_PX = 200.0


# --------------------------------------------------------------------------- data
@dataclass
class BoardView:
    """Detected board corners in one image.

    Attributes:
        image_points_px: (N, 2) distorted pixel coordinates (u, v).
        object_points_mm: (N, 3) the same corners in the board frame (mm, z = 0 for a flat board).
        name: image name, for messages.
    """

    image_points_px: np.ndarray
    object_points_mm: np.ndarray
    name: str = ""

    def __post_init__(self) -> None:
        self.image_points_px = np.asarray(self.image_points_px, np.float64).reshape(-1, 2)
        self.object_points_mm = np.asarray(self.object_points_mm, np.float64).reshape(-1, 3)


@dataclass
class Residuals:
    """Residuals of one hand-eye candidate.

    ``rms_px``/``max_px``: reprojection of all corners (px). ``rms_mm``/``max_mm``: board corners
    placed through each view (``G_i X T_cam_board_i``) against the common board pose Y (mm, in
    the base frame for eye-in-hand, in the flange frame for eye-to-hand). ``rms_deg``/``max_deg``:
    rotation between each view's implied board pose and Y (deg). Per-view lists follow the views.
    """

    rms_px: float
    max_px: float
    rms_mm: float
    max_mm: float
    rms_deg: float
    max_deg: float
    per_view_rms_px: list[float] = field(default_factory=list)
    per_view_mm: list[float] = field(default_factory=list)
    per_view_deg: list[float] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {k: (list(map(float, v)) if isinstance(v, list) else float(v)) for k, v in self.__dict__.items()}


@dataclass
class Candidate:
    """One method's answer (OpenCV initialiser or the refinement).

    ``T_X``: T_flange_cam (eye-in-hand) or T_base_cam (eye-to-hand); ``T_Y``: T_base_board or
    T_flange_board. ``ok`` False means it was discarded; ``note`` says why.
    """

    method: str
    ok: bool
    note: str = ""
    T_X: np.ndarray | None = None
    T_Y: np.ndarray | None = None
    residuals: Residuals | None = None
    seconds: float = 0.0


@dataclass
class HandEyeResult:
    """Outcome of a hand-eye calibration (mm, transforms 4x4)."""

    setup: str
    T_X: np.ndarray
    T_Y: np.ndarray
    method: str  #: the chosen candidate, e.g. "refined (from park)"
    residuals: Residuals
    candidates: list[Candidate]
    diversity: pose_diversity.PoseDiversity
    n_poses: int
    view_names: list[str]
    T_cam_board_pnp: list[np.ndarray]
    pnp_rms_px: list[float]
    notes: list[str] = field(default_factory=list)

    @property
    def T_flange_cam(self) -> np.ndarray:
        """Camera pose on the flange (eye-in-hand only)."""
        if self.setup != "eye-in-hand":
            raise AttributeError("T_flange_cam exists for eye-in-hand; this is eye-to-hand (see T_base_cam)")
        return self.T_X

    @property
    def T_base_board(self) -> np.ndarray:
        if self.setup != "eye-in-hand":
            raise AttributeError("T_base_board exists for eye-in-hand; this is eye-to-hand (see T_flange_board)")
        return self.T_Y

    @property
    def T_base_cam(self) -> np.ndarray:
        if self.setup != "eye-to-hand":
            raise AttributeError("T_base_cam exists for eye-to-hand; this is eye-in-hand (see T_flange_cam)")
        return self.T_X

    @property
    def T_flange_board(self) -> np.ndarray:
        if self.setup != "eye-to-hand":
            raise AttributeError("T_flange_board exists for eye-to-hand; this is eye-in-hand (see T_base_board)")
        return self.T_Y

    def candidate(self, method: str) -> Candidate | None:
        return next((c for c in self.candidates if c.method == method), None)


# --------------------------------------------------------------------------- helpers
def is_rotation(R: np.ndarray, tol: float = ORTHONORMAL_TOL) -> bool:
    """True for a finite 3x3 orthonormal matrix with det +1 (within ``tol``)."""
    R = np.asarray(R, float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        return False
    return bool(np.abs(R.T @ R - np.eye(3)).max() < tol and abs(np.linalg.det(R) - 1.0) < tol)


def project_to_rotation(M: np.ndarray) -> np.ndarray:
    """Nearest rotation (Frobenius) to a 3x3 matrix, by SVD."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def mean_transform(Ts: list[np.ndarray]) -> np.ndarray:
    """Chordal mean of rigid transforms: SVD-projected mean rotation, mean translation."""
    A = np.asarray(Ts, float)
    return make_T(project_to_rotation(A[:, :3, :3].mean(axis=0)), A[:, :3, 3].mean(axis=0))


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle (deg) of a rotation matrix."""
    c = (np.trace(R) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def transform_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(rotation error deg, translation error mm) of ``T_est`` against ``T_true``."""
    dR = T_est[:3, :3].T @ T_true[:3, :3]
    return rotation_angle_deg(dR), float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]))


def flange_to_G(T_base_flange: np.ndarray, setup: str) -> np.ndarray:
    """G_i of the chain ``G_i X T_cam_board_i = Y`` for a setup."""
    return T_base_flange if setup == "eye-in-hand" else invert_T(T_base_flange)


def board_pose_pnp(view: BoardView, camera: CameraModel) -> tuple[np.ndarray, float]:
    """``T_cam_board`` (mm) of one view by PnP, and its reprojection RMS (px).

    Raises CalibrationError naming the view when there are too few corners or PnP fails.
    """
    obj, img = view.object_points_mm, view.image_points_px
    if len(obj) < 6 or len(obj) != len(img):
        raise CalibrationError(
            f"View '{view.name}': {len(img)} corners were detected, at least 6 are needed. Retake the image "
            "with the whole board in view."
        )
    flat = np.ptp(obj[:, 2]) < 1e-9
    ok, rvec, tvec = cv2.solvePnP(obj, img, camera.K, camera.dist, flags=cv2.SOLVEPNP_IPPE if flat else cv2.SOLVEPNP_ITERATIVE)
    if ok:
        ok, rvec, tvec = cv2.solvePnP(obj, img, camera.K, camera.dist, rvec, tvec, useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok or not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
        raise CalibrationError(f"View '{view.name}': the board pose could not be computed (PnP failed). Retake the image.")
    uv, _ = cv2.projectPoints(obj, rvec, tvec, camera.K, camera.dist)
    rms = float(np.sqrt(((uv.reshape(-1, 2) - img) ** 2).sum(axis=1).mean()))
    return T_from_rvec_tvec(rvec, tvec), rms


def _residuals(
    T_X: np.ndarray, T_Y: np.ndarray, G: list[np.ndarray], views: list[BoardView], T_cb: list[np.ndarray], camera: CameraModel
) -> Residuals:
    per_px, all_sq, per_mm, per_deg, all_mm = [], [], [], [], []
    inv_X = invert_T(T_X)
    for Gi, v, Ci in zip(G, views, T_cb):
        T_pred = inv_X @ invert_T(Gi) @ T_Y
        rvec, tvec = rvec_tvec_from_T(T_pred)
        uv, _ = cv2.projectPoints(v.object_points_mm, rvec, tvec, camera.K, camera.dist)
        d2 = ((uv.reshape(-1, 2) - v.image_points_px) ** 2).sum(axis=1)
        per_px.append(float(np.sqrt(d2.mean())))
        all_sq.append(d2)
        Y_i = Gi @ T_X @ Ci  # board pose implied by this view
        p_i = v.object_points_mm @ Y_i[:3, :3].T + Y_i[:3, 3]
        p_Y = v.object_points_mm @ T_Y[:3, :3].T + T_Y[:3, 3]
        dmm = np.linalg.norm(p_i - p_Y, axis=1)
        all_mm.append(dmm)
        per_mm.append(float(np.sqrt((dmm**2).mean())))
        per_deg.append(rotation_angle_deg(T_Y[:3, :3].T @ Y_i[:3, :3]))
    sq = np.concatenate(all_sq)
    mm = np.concatenate(all_mm)
    deg = np.asarray(per_deg)
    return Residuals(
        rms_px=float(np.sqrt(sq.mean())),
        max_px=float(np.sqrt(sq.max())),
        rms_mm=float(np.sqrt((mm**2).mean())),
        max_mm=float(mm.max()),
        rms_deg=float(np.sqrt((deg**2).mean())),
        max_deg=float(deg.max()),
        per_view_rms_px=per_px,
        per_view_mm=per_mm,
        per_view_deg=per_deg,
    )


def _opencv_candidate(name: str, flag: int, G: list[np.ndarray], T_cb: list[np.ndarray]) -> tuple[np.ndarray | None, str]:
    """Run one OpenCV method; returns (X or None, note)."""
    R_g = [np.ascontiguousarray(g[:3, :3]) for g in G]
    t_g = [np.ascontiguousarray(g[:3, 3].reshape(3, 1)) for g in G]
    R_c = [np.ascontiguousarray(c[:3, :3]) for c in T_cb]
    t_c = [np.ascontiguousarray(c[:3, 3].reshape(3, 1)) for c in T_cb]
    try:
        R, t = cv2.calibrateHandEye(R_g, t_g, R_c, t_c, method=flag)
    except cv2.error as exc:
        return None, f"{name}: OpenCV failed ({str(exc).strip().splitlines()[-1][:120]}); discarded."
    R = np.asarray(R, float)
    t = np.asarray(t, float).reshape(-1)
    if R.shape != (3, 3) or t.size != 3 or not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        return None, f"{name}: returned NaN or an empty result; discarded."
    if not is_rotation(R, 1e-4):
        return None, f"{name}: returned a matrix that is not a rotation (not orthonormal); discarded."
    return make_T(project_to_rotation(R), t), ""


def _pack(T_X: np.ndarray, T_Y: np.ndarray) -> np.ndarray:
    rx, tx = rvec_tvec_from_T(T_X)
    ry, ty = rvec_tvec_from_T(T_Y)
    return np.concatenate([rx, tx, ry, ty])


def _unpack(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return T_from_rvec_tvec(p[0:3], p[3:6]), T_from_rvec_tvec(p[6:9], p[9:12])


def refine(
    T_X0: np.ndarray,
    T_Y0: np.ndarray,
    G: list[np.ndarray],
    views: list[BoardView],
    camera: CameraModel,
    max_nfev: int = 200,
) -> tuple[np.ndarray, np.ndarray, object]:
    """Joint least-squares refinement of X and Y on the reprojection error of all corners (px).

    Returns (T_X, T_Y, scipy OptimizeResult).
    """
    inv_G = [invert_T(g) for g in G]
    obj = [v.object_points_mm for v in views]
    img = np.concatenate([v.image_points_px for v in views])

    def fun(p: np.ndarray) -> np.ndarray:
        X, Y = _unpack(p)
        inv_X = invert_T(X)
        out = []
        for iG, o in zip(inv_G, obj):
            rvec, tvec = rvec_tvec_from_T(inv_X @ iG @ Y)
            uv, _ = cv2.projectPoints(o, rvec, tvec, camera.K, camera.dist)
            out.append(uv.reshape(-1, 2))
        return (np.concatenate(out) - img).ravel()

    p0 = _pack(T_X0, T_Y0)
    # Scale: rotations (rad) ~ 1e-3, translations (mm) ~ 1.
    x_scale = np.array([1e-3] * 3 + [1.0] * 3 + [1e-3] * 3 + [1.0] * 3)
    res = least_squares(fun, p0, method="lm", x_scale=x_scale, max_nfev=max_nfev * 13, xtol=1e-12, ftol=1e-12)
    X, Y = _unpack(res.x)
    return X, Y, res


# --------------------------------------------------------------------------- main entry
def calibrate_hand_eye(
    T_base_flange: list[np.ndarray],
    views: list[BoardView],
    camera: CameraModel,
    setup: str = "eye-in-hand",
    methods: tuple[str, ...] = tuple(OPENCV_METHODS),
    check_poses: bool = True,
    progress: Progress | None = None,
) -> HandEyeResult:
    """Hand-eye calibration from robot flange poses and board views taken at them.

    Args:
        T_base_flange: flange pose of each view, 4x4 mm (from the controller).
        views: board corners detected in each view (same order as the poses).
        camera: the camera's intrinsic calibration.
        setup: "eye-in-hand" (camera on the flange) or "eye-to-hand" (camera fixed in the cell).
        methods: OpenCV initialisers to run (names of OPENCV_METHODS).
        check_poses: refuse degenerate pose sets (leave True except in tests of the guard).
        progress: optional progress/cancel.

    Returns:
        HandEyeResult with the chosen X, Y and every candidate.

    Raises:
        InputError for mismatched inputs, CalibrationError for degenerate poses or no usable method.
    """
    if setup not in SETUPS:
        raise InputError(f"Unknown hand-eye setup '{setup}'; use eye-in-hand or eye-to-hand.")
    if len(T_base_flange) != len(views):
        raise InputError(f"{len(T_base_flange)} robot poses but {len(views)} board views; every view needs its pose.")
    Tb = [np.asarray(T, float).reshape(4, 4) for T in T_base_flange]
    names = [v.name or f"view {i + 1}" for i, v in enumerate(views)]
    for T, nm in zip(Tb, names):
        if not (np.all(np.isfinite(T)) and is_rotation(T[:3, :3], 1e-4)):
            raise InputError(
                f"The robot pose of '{nm}' is not a valid rigid transform (rotation not orthonormal or not a number). "
                "Check the pose format and the angle units (degrees)."
            )
    notes: list[str] = []
    div = pose_diversity.assess(Tb)
    if check_poses and div.degenerate:
        raise CalibrationError("The pose set cannot give a reliable hand-eye calibration. " + div.message())
    if len(views) < 3:
        raise CalibrationError(f"Only {len(views)} views; hand-eye calibration needs at least 3 (10 or more recommended).")
    report(progress, 0.02, "Board pose in every view")

    T_cb: list[np.ndarray] = []
    pnp_rms: list[float] = []
    for i, v in enumerate(views):
        v.name = names[i]
        T, r = board_pose_pnp(v, camera)
        T_cb.append(T)
        pnp_rms.append(r)
    G = [flange_to_G(T, setup) for T in Tb]
    report(progress, 0.1, "OpenCV initialisers")

    import time

    cands: list[Candidate] = []
    for k, name in enumerate(methods):
        if name not in OPENCV_METHODS:
            raise InputError(f"Unknown hand-eye method '{name}'; known: {', '.join(OPENCV_METHODS)}.")
        t0 = time.perf_counter()
        X, note = _opencv_candidate(name, OPENCV_METHODS[name], G, T_cb)
        c = Candidate(name, False, note)
        if X is not None:
            Y = mean_transform([g @ X @ C for g, C in zip(G, T_cb)])
            res = _residuals(X, Y, G, views, T_cb, camera)
            if not np.isfinite(res.rms_px) or res.rms_px > MAX_CANDIDATE_RMS_PX:
                c.note = f"{name}: inconsistent with the images (reprojection RMS {res.rms_px:.3g} px); discarded."
            else:
                c = Candidate(name, True, "", X, Y, res)
        c.seconds = time.perf_counter() - t0
        if not c.ok:
            notes.append(c.note)
        cands.append(c)
        report(progress, 0.1 + 0.4 * (k + 1) / max(1, len(methods)), f"{name} done")

    good = [c for c in cands if c.ok]
    if not good:
        raise CalibrationError(
            "No hand-eye method gave a usable result. " + " ".join(notes) +
            " Check that the pose format (--pose-format) and the angle units (degrees) match the controller, "
            "and that each image belongs to the pose on its row."
        )
    start = min(good, key=lambda c: c.residuals.rms_px)
    report(progress, 0.55, f"Refining from {start.method}")
    t0 = time.perf_counter()
    X, Y, opt = refine(start.T_X, start.T_Y, G, views, camera)
    ref_ok = bool(np.all(np.isfinite(X)) and np.all(np.isfinite(Y)) and is_rotation(X[:3, :3], 1e-6))
    if ref_ok:
        res = _residuals(X, Y, G, views, T_cb, camera)
        refined = Candidate(f"refined (from {start.method})", True, "", X, Y, res, time.perf_counter() - t0)
    else:
        refined = Candidate("refined", False, "refinement did not converge to a valid transform; discarded.")
        notes.append(refined.note)
    cands.append(refined)
    report(progress, 0.95, "Residuals")
    best = min((c for c in cands if c.ok), key=lambda c: c.residuals.rms_px)
    if best.residuals.rms_px > 5.0:
        notes.append(
            f"The best reprojection RMS is {best.residuals.rms_px:.2f} px, far above the image noise. Check the pose "
            "format, that angles are in degrees, and that each image belongs to its pose."
        )
    notes.extend(div.hints)
    report(progress, 1.0, "Done")
    return HandEyeResult(
        setup=setup,
        T_X=best.T_X,
        T_Y=best.T_Y,
        method=best.method,
        residuals=best.residuals,
        candidates=cands,
        diversity=div,
        n_poses=len(views),
        view_names=names,
        T_cam_board_pnp=T_cb,
        pnp_rms_px=pnp_rms,
        notes=notes,
    )
