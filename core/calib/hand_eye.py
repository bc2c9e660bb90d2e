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
2. board pose per view by PnP (``cv2.solvePnP``, IPPE then iterative LM);
3. OpenCV's Tsai, Park, Horaud, Andreff and Daniilidis methods as initialisers; every result is
   guarded (OpenCV exception, NaN, non-orthonormal -> discarded with a note, never used);
   Y follows from each X by a chordal mean over the views;
4. joint non-linear refinement (``scipy.optimize.least_squares``, LM, analytic Jacobian) of X
   and Y on the reprojection error of all corners of all views, started from the best
   initialiser. The reported flange poses are measurements too: each gets a 6-dof correction
   with a Gaussian prior of the robot's pose noise (``pose_sigma_mm``/``pose_sigma_deg``), which
   makes this the maximum-likelihood estimate under image and robot noise (``_Problem``);
5. residuals of every candidate, with the poses as reported: reprojection RMS/max (px); "through
   the board": the board pose implied by each view (``G_i X T_cam_board_i``) against Y, as
   RMS/max corner distance (mm) and rotation angle (deg); the pose corrections the candidate
   implies; and a score sqrt(2 cost / dof) of the joint likelihood (~1 when the noise explains
   the residuals).
The result holds every method's candidate side by side and names the best (lowest score);
``HandEyeResult.acceptable`` is False when even the best score exceeds ``ACCEPT_SCORE``.
"""
from __future__ import annotations

import contextlib
import math
import re
import time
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
#: A result whose score (residuals in units of the expected noise) exceeds this is not to be
#: trusted: wrong pose convention, degrees/radians, images not matching their poses.
ACCEPT_SCORE = 10.0
#: Default tolerance on the estimated (1-sigma, RMS over the axes) uncertainty of X: a result
#: whose position is less certain than this (mm) or whose orientation is less certain than this
#: (deg) is not acceptable (the pose set is too weak). See ``Uncertainty``.
MAX_UNCERTAINTY_MM = 0.3
MAX_UNCERTAINTY_DEG = 0.06
#: The robot's positions and the camera's view of the board must agree in scale to this fraction
#: (a factor 1000 = metres, 25.4 = inches, or a wrong board square size). See ``position_scale``.
SCALE_TOL = 0.05
#: An initialiser whose score is above ACCEPT_SCORE and this many times the best initialiser's
#: is marked failed (kept in the table with its residuals, never used).
FAR_OFF_FACTOR = 3.0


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
    """Residuals of one hand-eye candidate, all with the poses as the controller reported them.

    ``rms_px``/``max_px``: reprojection of all corners through the chain (px). ``rms_mm``/``max_mm``:
    board corners placed through each view (``G_i X T_cam_board_i``) against the common board pose Y
    (mm; base frame for eye-in-hand, flange frame for eye-to-hand). ``rms_deg``/``max_deg``: rotation
    between each view's implied board pose and Y (deg). ``pose_rms_mm``/``pose_rms_deg``: RMS of the
    flange-pose corrections that make every view agree (per axis / per rotation component), i.e.
    the robot pose noise this candidate implies. ``score``: sqrt(2 cost / dof) of the joint
    likelihood (~1 when the noise model fits; the lowest is the best candidate).
    Per-view lists follow the views.
    """

    rms_px: float
    max_px: float
    rms_mm: float
    max_mm: float
    rms_deg: float
    max_deg: float
    pose_rms_mm: float = float("nan")
    pose_rms_deg: float = float("nan")
    score: float = float("nan")
    per_view_rms_px: list[float] = field(default_factory=list)
    per_view_mm: list[float] = field(default_factory=list)
    per_view_deg: list[float] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {k: (list(map(float, v)) if isinstance(v, list) else float(v)) for k, v in self.__dict__.items()}


@dataclass
class Uncertainty:
    """Estimated 1-sigma uncertainty of X (``T_flange_cam`` or ``T_base_cam``) from the refinement.

    From the Gauss-Newton covariance (J^T J)^-1 of the joint problem at the solution (image and
    robot-pose noise as modelled), marginalised over Y and the pose corrections, and inflated by
    score^2 when the residuals exceed the noise model. ``sigma_mm``: per axis of the translation
    (mm, in the flange frame for eye-in-hand / base frame for eye-to-hand); ``sigma_deg``: per axis
    of a small rotation of the camera (deg, same frame). ``position_mm`` / ``rotation_deg``: RMS
    radius (sqrt of the trace), i.e. the expected size of the error vector.
    """

    sigma_mm: np.ndarray
    sigma_deg: np.ndarray
    position_mm: float
    rotation_deg: float

    def to_dict(self) -> dict:
        return {"sigma_mm": [float(v) for v in self.sigma_mm], "sigma_deg": [float(v) for v in self.sigma_deg],
                "position_mm": float(self.position_mm), "rotation_deg": float(self.rotation_deg)}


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
    image_sigma_px: float = float("nan")
    pose_sigma_mm: float = float("nan")
    pose_sigma_deg: float = float("nan")
    notes: list[str] = field(default_factory=list)
    #: estimated uncertainty of X (None when it could not be computed: the result is then not acceptable)
    uncertainty: Uncertainty | None = None
    #: why the result must not be used (empty = acceptable): residuals far above the noise, X too uncertain
    problems: list[str] = field(default_factory=list)
    #: robot translation / camera-seen translation (1 = units agree; see ``position_scale``)
    position_scale: float = float("nan")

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

    @property
    def acceptable(self) -> bool:
        """False when the result must not be saved: residuals far above the noise (ACCEPT_SCORE) or X
        more uncertain than the tolerance; ``problems`` says why."""
        return not self.problems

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


@contextlib.contextmanager
def _quiet_opencv():
    """Silence OpenCV's own log lines (e.g. "[ERROR:0@...] calibrateHandEyeTsai ... failed!") for a call;
    failures are reported in our words instead."""
    try:
        level = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    except AttributeError:  # a build without the logging utilities
        yield
        return
    try:
        yield
    finally:
        cv2.utils.logging.setLogLevel(level)


def _cv_reason(exc: Exception) -> str:
    """The short reason of an OpenCV error, without source paths ("Iterations do not converge")."""
    text = str(exc).strip().splitlines()[-1] if str(exc).strip() else "unknown error"
    m = re.search(r"error: \(-?\d+:([^)]*)\)\s*(.*)", text)
    if m:
        text = (m.group(1).strip() + (": " + m.group(2).strip() if m.group(2).strip() else "")).strip()
    return text[:100]


def _opencv_candidate(name: str, flag: int, G: list[np.ndarray], T_cb: list[np.ndarray]) -> tuple[np.ndarray | None, str]:
    """Run one OpenCV method; returns (X or None, note)."""
    R_g = [np.ascontiguousarray(g[:3, :3]) for g in G]
    t_g = [np.ascontiguousarray(g[:3, 3].reshape(3, 1)) for g in G]
    R_c = [np.ascontiguousarray(c[:3, :3]) for c in T_cb]
    t_c = [np.ascontiguousarray(c[:3, 3].reshape(3, 1)) for c in T_cb]
    try:
        with _quiet_opencv():
            R, t = cv2.calibrateHandEye(R_g, t_g, R_c, t_c, method=flag)
    except cv2.error as exc:
        return None, f"{name}: OpenCV's method failed on this pose set ({_cv_reason(exc)}); discarded."
    R = np.asarray(R, float)
    t = np.asarray(t, float).reshape(-1)
    if R.shape != (3, 3) or t.size != 3 or not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        return None, f"{name}: returned NaN or an empty result; discarded."
    if not is_rotation(R, 1e-4):
        return None, f"{name}: returned a matrix that is not a rotation (not orthonormal); discarded."
    return make_T(project_to_rotation(R), t), ""


def _hat(a: np.ndarray) -> np.ndarray:
    """Skew matrices [a]x of (..., 3) vectors: (..., 3, 3)."""
    a = np.asarray(a, float)
    z = np.zeros(a.shape[:-1])
    return np.stack(
        [np.stack([z, -a[..., 2], a[..., 1]], -1), np.stack([a[..., 2], z, -a[..., 0]], -1),
         np.stack([-a[..., 1], a[..., 0], z], -1)], -2,
    )


def _exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrices Exp(w) of (..., 3) rotation vectors (rad): (..., 3, 3)."""
    w = np.asarray(w, float)
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    W = _hat(w)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    A = np.where(small, 1.0, np.sin(ths) / ths)
    B = np.where(small, 0.5, (1 - np.cos(ths)) / ths**2)
    return np.eye(3) + A * W + B * (W @ W)


def _jr(w: np.ndarray) -> np.ndarray:
    """Right Jacobian of SO(3) at rotation vectors (..., 3): d Exp(w + dw) = Exp(w) Exp(Jr dw)."""
    w = np.asarray(w, float)
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    W = _hat(w)
    small = th < 1e-6
    ths = np.where(small, 1.0, th)
    A = np.where(small, 0.5, (1 - np.cos(ths)) / ths**2)
    B = np.where(small, 1.0 / 6.0, (ths - np.sin(ths)) / ths**3)
    return np.eye(3) - A * W + B * (W @ W)


def _perturbed(T0: np.ndarray, p6: np.ndarray) -> np.ndarray:
    """T0 with a local correction: rotation T0.R @ Exp(p6[:3]), translation T0.t + p6[3:]."""
    return make_T(T0[:3, :3] @ _exp(p6[:3]), T0[:3, 3] + p6[3:6])


def _distort(camera: CameraModel, xy: np.ndarray) -> np.ndarray:
    """OpenCV distortion of normalised coordinates (N, 2) -> distorted normalised (N, 2)."""
    d = np.zeros(14)
    d[: min(14, camera.dist.size)] = camera.dist[:14]
    if np.any(d[12:] != 0):
        raise CalibrationError("The camera uses the tilted-sensor distortion model, which hand-eye refinement does not support.")
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d[:12]
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    r4 = r2 * r2
    rad = (1 + k1 * r2 + k2 * r4 + k3 * r4 * r2) / (1 + k4 * r2 + k5 * r4 + k6 * r4 * r2)
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r4
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + s3 * r2 + s4 * r4
    return np.column_stack([xd, yd])


def project_with_jacobian(camera: CameraModel, p_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) of camera-frame points (N, 3, mm) and d(uv)/d(p_cam) (N, 2, 3).

    Same model as ``cv2.projectPoints`` (k1..k6, p1, p2, s1..s4); the distortion's derivative is
    taken by central differences (h = 1e-7 in normalised units), the rest analytically.
    """
    z = p_cam[:, 2]
    xy = p_cam[:, :2] / z[:, None]
    K = camera.K
    dd = _distort(camera, xy)
    uv = np.column_stack([K[0, 0] * dd[:, 0] + K[0, 1] * dd[:, 1] + K[0, 2], K[1, 1] * dd[:, 1] + K[1, 2]])
    h = 1e-7
    Dx = (_distort(camera, xy + [h, 0]) - _distort(camera, xy - [h, 0])) / (2 * h)
    Dy = (_distort(camera, xy + [0, h]) - _distort(camera, xy - [0, h])) / (2 * h)
    D = np.stack([Dx, Dy], axis=-1)  # (N, 2 [xd, yd], 2 [x, y])
    K2 = K[:2, :2]
    dn = np.zeros((len(z), 2, 3))
    dn[:, 0, 0] = 1 / z
    dn[:, 1, 1] = 1 / z
    dn[:, 0, 2] = -xy[:, 0] / z
    dn[:, 1, 2] = -xy[:, 1] / z
    J = np.einsum("ab,nbc,ncd->nad", K2, D, dn)
    return uv, J


@dataclass
class NoiseModel:
    """Noise assumed by the refinement: image corners (px per coordinate) and reported robot poses.

    ``pose_sigma_mm`` is per translation axis, ``pose_sigma_deg`` per rotation-vector component.
    """

    image_sigma_px: float
    pose_sigma_mm: float
    pose_sigma_deg: float


class _Problem:
    """The joint least-squares problem behind the refinement and the candidate scores.

    Unknowns: X and Y (local 6-vectors [rotation vector, translation] around their start) and a
    correction of every reported flange pose (6 per view: rotation vector in the flange frame,
    translation in the base frame). Residuals: reprojection of every corner / image sigma, and
    each pose correction / its sigma (the controller's reported pose is a measurement too). With
    zero pose sigma this is plain reprojection refinement of X and Y; with the robot's noise it is
    the maximum-likelihood estimate under both noise sources. Jacobians are analytic.
    """

    def __init__(self, T_base_flange: list[np.ndarray], setup: str, views: list[BoardView], camera: CameraModel, noise: NoiseModel):
        self.setup = setup
        self.camera = camera
        self.noise = noise
        self.n = len(views)
        self.P = np.concatenate([v.object_points_mm for v in views])
        self.img = np.concatenate([v.image_points_px for v in views])
        self.idx = np.concatenate([np.full(len(v.object_points_mm), i) for i, v in enumerate(views)])
        Tb = np.asarray(T_base_flange, float)
        self.R_rep = Tb[:, :3, :3]
        self.t_rep = Tb[:, :3, 3]
        self.use_prior = noise.pose_sigma_mm > 0 and noise.pose_sigma_deg > 0
        self.prior_w = (
            np.array([1.0 / math.radians(noise.pose_sigma_deg)] * 3 + [1.0 / noise.pose_sigma_mm] * 3) if self.use_prior else None
        )

    def dof(self) -> int:
        return 2 * len(self.P) - 12

    def evaluate(
        self, X0: np.ndarray, Y0: np.ndarray, px: np.ndarray, py: np.ndarray, deltas: np.ndarray, need_jac: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Image residuals (2M,) in units of sigma, d/d(X, Y) (2M, 12), d/d(deltas) (2M, 6) per point.

        ``px``/``py`` are the local corrections of X0/Y0; ``deltas`` (N, 6) the pose corrections.
        """
        wx, vx, wy, vy = px[:3], px[3:], py[:3], py[3:]
        Ex, Ey = _exp(wx), _exp(wy)
        Rx, tX = X0[:3, :3] @ Ex, X0[:3, 3] + vx
        Ry, tY = Y0[:3, :3] @ Ey, Y0[:3, 3] + vy
        wi, vi = deltas[:, :3], deltas[:, 3:]
        Ei = _exp(wi)
        Ri = self.R_rep @ Ei
        ti = self.t_rep + vi
        k = self.idx
        P = self.P
        Rik, tik = Ri[k], ti[k]
        if self.setup == "eye-in-hand":
            # p_cam = Rx^T (Ri^T (Ry P + tY - ti) - tX)
            qb = P @ Ry.T + tY
            qf = np.einsum("nba,nb->na", Rik, qb - tik)
        else:
            # p_cam = Rx^T (Ri (Ry P + tY) + ti - tX)
            qf = P @ Ry.T + tY
            qb = np.einsum("nab,nb->na", Rik, qf) + tik
        inner = (qf if self.setup == "eye-in-hand" else qb) - tX
        pc = inner @ Rx
        uv, Jp = project_with_jacobian(self.camera, pc)
        r = (uv - self.img).ravel() / self.noise.image_sigma_px
        if not need_jac:
            return r, None, None
        s = 1.0 / self.noise.image_sigma_px
        m = len(P)
        dXY = np.zeros((m, 3, 12))
        RxT = Rx.T
        a = inner @ X0[:3, :3]  # R_X0^T (inner)
        dXY[:, :, 0:3] = RxT @ X0[:3, :3] @ _hat(a) @ _jr(-wx)
        dXY[:, :, 3:6] = -RxT
        dP = np.zeros((m, 3, 6))
        if self.setup == "eye-in-hand":
            A = RxT @ np.transpose(Rik, (0, 2, 1))  # d pc / d qb
            dXY[:, :, 6:9] = -A @ Ry @ _hat(P) @ _jr(wy)
            dXY[:, :, 9:12] = A
            b = np.einsum("nba,nb->na", self.R_rep[k], qb - tik)  # R_rep^T (qb - ti)
            dP[:, :, 0:3] = RxT @ (np.transpose(Ei[k], (0, 2, 1)) @ _hat(b) @ _jr(-wi)[k])
            dP[:, :, 3:6] = -A
        else:
            A = RxT @ Rik  # d pc / d qf
            dXY[:, :, 6:9] = -A @ Ry @ _hat(P) @ _jr(wy)
            dXY[:, :, 9:12] = A
            dP[:, :, 0:3] = -RxT @ Rik @ _hat(qf) @ _jr(wi)[k]
            dP[:, :, 3:6] = RxT
        jXY = np.einsum("nab,nbc->nac", Jp, dXY).reshape(2 * m, 12) * s
        jP = np.einsum("nab,nbc->nac", Jp, dP).reshape(2 * m, 6) * s
        return r, jXY, jP

    def _assemble(self, X0, Y0, px, py, deltas, with_xy: bool):
        """Residuals and the dense Jacobian of the whole problem."""
        r, jXY, jP = self.evaluate(X0, Y0, px, py, deltas)
        m2 = len(r)
        n = self.n
        off = 12 if with_xy else 0
        cols = off + (6 * n if self.use_prior else 0)
        rows = m2 + (6 * n if self.use_prior else 0)
        J = np.zeros((rows, cols))
        if with_xy:
            J[:m2, :12] = jXY
        if self.use_prior:
            rowv = np.repeat(self.idx, 2)
            cidx = off + 6 * rowv[:, None] + np.arange(6)[None, :]
            J[np.arange(m2)[:, None], cidx] = jP
            J[m2 + np.arange(6 * n), off + np.arange(6 * n)] = np.tile(self.prior_w, n)
            r = np.concatenate([r, (deltas * self.prior_w).ravel()])
        return r, J

    def solve_deltas(self, X: np.ndarray, Y: np.ndarray, iterations: int = 3) -> tuple[np.ndarray, float]:
        """Best pose corrections for fixed X, Y; returns (deltas (N, 6), cost = 0.5 sum r^2).

        The views are independent for fixed X, Y, so this is N separate 6-parameter problems,
        solved together by a few Gauss-Newton steps on their 6x6 normal equations (used to
        score the initialisers; the refinement itself is scipy's).
        """
        z6 = np.zeros(6)
        d = np.zeros((self.n, 6))
        if not self.use_prior:
            r, _, _ = self.evaluate(X, Y, z6, z6, d, need_jac=False)
            return d, 0.5 * float(r @ r)
        W = np.diag(self.prior_w**2)
        rowv = np.repeat(self.idx, 2)
        best_cost, best_d = np.inf, d
        for _ in range(iterations + 1):
            r, _, jP = self.evaluate(X, Y, z6, z6, d)
            rp = (d * self.prior_w).ravel()
            cost = 0.5 * float(r @ r + rp @ rp)
            if cost < best_cost:
                best_cost, best_d = cost, d.copy()
            elif cost > best_cost:
                break
            H = np.zeros((self.n, 6, 6))
            g = np.zeros((self.n, 6))
            np.add.at(H, rowv, jP[:, :, None] * jP[:, None, :])
            np.add.at(g, rowv, jP * r[:, None])
            H += W
            g += d * self.prior_w**2
            try:
                step = np.linalg.solve(H, -g[..., None])[..., 0]
            except np.linalg.LinAlgError:
                break
            d = d + step
        return best_d, best_cost

    def refine(self, X0: np.ndarray, Y0: np.ndarray, max_nfev: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray, object]:
        """Joint refinement of X, Y (and the pose corrections); returns (X, Y, deltas, OptimizeResult)."""
        nd = 6 * self.n if self.use_prior else 0
        cache: dict = {}

        def split(p):
            d = p[12:].reshape(self.n, 6) if nd else np.zeros((self.n, 6))
            return p[0:6], p[6:12], d

        def fun(p):
            px, py, d = split(p)
            if nd:
                cache["rJ"] = self._assemble(X0, Y0, px, py, d, True)
            else:
                r, jXY, _ = self.evaluate(X0, Y0, px, py, d)
                cache["rJ"] = (r, jXY)
            cache["p"] = p.copy()
            return cache["rJ"][0]

        def jac(p):
            if "p" not in cache or not np.array_equal(cache["p"], p):
                fun(p)
            return cache["rJ"][1]

        res = least_squares(fun, np.zeros(12 + nd), jac=jac, method="lm", x_scale="jac", xtol=1e-12, ftol=1e-12,
                            gtol=1e-12, max_nfev=max_nfev)
        px, py, d = split(res.x)
        return _perturbed(X0, px), _perturbed(Y0, py), d, res


def estimate_image_sigma(views: list[BoardView], pnp_rms_px: list[float], floor_px: float = 0.02) -> float:
    """Corner noise (px per coordinate) from the free per-view PnP fits (6 unknowns per view)."""
    n = np.array([len(v.object_points_mm) for v in views], float)
    rms = np.asarray(pnp_rms_px, float)
    dof = float(np.sum(2 * n - 6))
    return max(floor_px, math.sqrt(float(np.sum(n * rms**2)) / max(1.0, dof)))


def position_scale(G: list[np.ndarray], T_cb: list[np.ndarray], R_X: np.ndarray,
                   min_free_travel_mm: float = 2.0) -> tuple[float, float, float]:
    """Scale between the robot's translations and the board translations the camera saw.

    With the rotation of X known (it follows from the rotations alone, so unit errors in the
    positions do not affect it), the translation part of ``G_i X T_cam_board_i = Y`` is linear in
    t_X, t_Y and a common scale s of the robot translations:
    ``R_Gi t_X - t_Y + s t_Gi = -R_Gi R_X t_cbi``, solved by least squares.

    s is only observable from the part of the travel that is not a rotation about one fixed point
    (a robot pivoting exactly about the board would look the same with any position unit): that
    part as the camera saw it, RMS per view, is ``free_travel_mm``; below ``min_free_travel_mm``,
    or when the robot's and the camera's free parts are not proportional (correlation < 0.9),
    s is NaN (not observable).

    Returns (s, 1-sigma of s, free_travel_mm). s = 1 when the robot positions are in mm and the
    board's square size is right; ~1000 means metres, 25.4 inches, 10 centimetres.
    """
    n = len(G)
    if n < 3:
        return float("nan"), float("nan"), 0.0
    A = np.zeros((3 * n, 6))
    tg = np.zeros(3 * n)
    b = np.zeros(3 * n)
    for i, (g, c) in enumerate(zip(G, T_cb)):
        A[3 * i:3 * i + 3, 0:3] = g[:3, :3]
        A[3 * i:3 * i + 3, 3:6] = -np.eye(3)
        tg[3 * i:3 * i + 3] = g[:3, 3]
        b[3 * i:3 * i + 3] = -g[:3, :3] @ R_X @ c[:3, 3]
    # The parts of the robot's translations (robot units) and of the camera-seen translations (mm)
    # that t_X and t_Y cannot absorb (not a pivot motion): they must be proportional, by s.
    Q, _ = np.linalg.qr(A)
    free = tg - Q @ (Q.T @ tg)
    bf = b - Q @ (Q.T @ b)
    free_travel = float(np.sqrt((bf @ bf) / n))  # as the camera saw it, mm
    nf, nb = float(np.linalg.norm(free)), float(np.linalg.norm(bf))
    if free_travel < min_free_travel_mm or nf == 0.0:
        return float("nan"), float("nan"), free_travel
    rho = float(free @ bf) / (nf * nb)
    if abs(rho) < 0.9:  # no common free motion: noise on both sides (or poses not matching the images)
        return float("nan"), float("nan"), free_travel
    s = float(free @ bf / (free @ free))
    r = bf - s * free
    dof = max(1, 3 * n - 7)
    sigma = math.sqrt(float(r @ r) / dof) / nf
    return s, sigma, free_travel


def _scale_problem(s: float, s_sigma: float) -> str:
    """Technician's text for a scale mismatch (empty when the units agree)."""
    if not np.isfinite(s) or abs(s - 1.0) <= max(SCALE_TOL, 4.0 * s_sigma if np.isfinite(s_sigma) else 0.0):
        return ""
    if s <= 0:
        return ("The robot's movements and what the camera saw do not match at all (they point in opposite "
                "directions): check the pose format and that each image belongs to the pose on its row.")
    cases = ((1000.0, "the robot positions look like metres: x, y, z must be in mm (multiply them by 1000)"),
             (100.0, "the robot positions look like decimetres: x, y, z must be in mm"),
             (10.0, "the robot positions look like centimetres: x, y, z must be in mm (multiply them by 10)"),
             (25.4, "the robot positions look like inches: x, y, z must be in mm (multiply them by 25.4)"),
             (0.001, "the robot positions look like micrometres: x, y, z must be in mm (divide them by 1000)"))
    what = next((t for f, t in cases if abs(s / f - 1.0) < 0.1), "")
    head = (f"The robot moved {1 / s:.4g} times the distance the camera saw the board move (positions and "
            f"board disagree in scale by {s:.4g}x, allowed {SCALE_TOL * 100:.0f} %)")
    if what:
        return f"{head}: {what}."
    return (f"{head}. Check that x, y, z are in mm and that the board chosen (--target / Board) has the "
            "square size of the board in the cell.")


def estimate_uncertainty(problem: "_Problem", X: np.ndarray, Y: np.ndarray, deltas: np.ndarray,
                         score: float) -> Uncertainty | None:
    """1-sigma uncertainty of X at the refined solution (see ``Uncertainty``); None if singular."""
    z6 = np.zeros(6)
    _, J = problem._assemble(X, Y, z6, z6, deltas, True)
    H = J.T @ J
    try:
        # Marginal covariance of X = the 6x6 top-left block of H^-1.
        E = np.zeros((H.shape[0], 6))
        E[:6, :6] = np.eye(6)
        C = np.linalg.solve(H, E)[:6, :6]
    except np.linalg.LinAlgError:
        return None
    C = 0.5 * (C + C.T) * max(1.0, float(score) ** 2 if np.isfinite(score) else 1.0)
    ev = np.linalg.eigvalsh(C)
    if not np.all(np.isfinite(C)) or ev.min() < -1e-12 * max(1.0, ev.max()):
        return None
    R = X[:3, :3]
    C_rot = R @ C[:3, :3] @ R.T  # local rotation (camera frame) -> the frame of the translation
    C_t = C[3:6, 3:6]
    return Uncertainty(
        sigma_mm=np.sqrt(np.maximum(0.0, np.diag(C_t))),
        sigma_deg=np.degrees(np.sqrt(np.maximum(0.0, np.diag(C_rot)))),
        position_mm=float(math.sqrt(max(0.0, np.trace(C_t)))),
        rotation_deg=float(math.degrees(math.sqrt(max(0.0, np.trace(C_rot))))),
    )


def cramer_rao_bound(
    T_base_flange_true: list[np.ndarray], views: list[BoardView], camera: CameraModel, T_X: np.ndarray, T_Y: np.ndarray,
    setup: str = "eye-in-hand", image_sigma_px: float = 0.05, pose_sigma_mm: float = 0.1, pose_sigma_deg: float = 0.02,
) -> Uncertainty:
    """The Cramer-Rao bound on X for a pose set: the uncertainty no unbiased estimator can beat.

    The Fisher information of the joint problem (``_Problem``) at the true X, Y and true flange
    poses, for corner noise ``image_sigma_px`` and robot pose noise ``pose_sigma_mm`` /
    ``pose_sigma_deg``; ``views`` give which corners are seen (their image points are not used).
    ``position_mm`` / ``rotation_deg`` of the result are the smallest achievable RMS errors (for
    benchmarks: an estimator is efficient when its RMS error matches them).
    """
    pr = _Problem([np.asarray(T, float) for T in T_base_flange_true], setup, views, camera,
                  NoiseModel(image_sigma_px, pose_sigma_mm, pose_sigma_deg))
    unc = estimate_uncertainty(pr, np.asarray(T_X, float), np.asarray(T_Y, float), np.zeros((len(views), 6)), 1.0)
    if unc is None:
        raise CalibrationError("The Fisher information of this pose set is singular (X is not observable).")
    return unc


# --------------------------------------------------------------------------- main entry
def _score(problem: _Problem, X: np.ndarray, Y: np.ndarray, deltas: np.ndarray | None = None, cost: float | None = None) -> tuple[float, float, float]:
    """(score, pose_rms_mm, pose_rms_deg) of a candidate; solves the pose corrections if not given."""
    if deltas is None or cost is None:
        deltas, cost = problem.solve_deltas(X, Y)
    score = math.sqrt(2.0 * cost / max(1, problem.dof()))
    return score, float(np.sqrt((deltas[:, 3:] ** 2).mean())), float(np.degrees(np.sqrt((deltas[:, :3] ** 2).mean())))


def calibrate_hand_eye(
    T_base_flange: list[np.ndarray],
    views: list[BoardView],
    camera: CameraModel,
    setup: str = "eye-in-hand",
    methods: tuple[str, ...] = tuple(OPENCV_METHODS),
    pose_sigma_mm: float = 0.1,
    pose_sigma_deg: float = 0.02,
    image_sigma_px: float | None = None,
    check_poses: bool = True,
    progress: Progress | None = None,
    max_uncertainty_mm: float = MAX_UNCERTAINTY_MM,
    max_uncertainty_deg: float = MAX_UNCERTAINTY_DEG,
) -> HandEyeResult:
    """Hand-eye calibration from robot flange poses and board views taken at them.

    Args:
        T_base_flange: flange pose of each view, 4x4 mm (as the controller reported it).
        views: board corners detected in each view (same order as the poses).
        camera: the camera's intrinsic calibration.
        setup: "eye-in-hand" (camera on the flange) or "eye-to-hand" (camera fixed in the cell).
        methods: OpenCV initialisers to run (names of OPENCV_METHODS).
        pose_sigma_mm / pose_sigma_deg: the controller's pose noise (per axis), which the joint
            refinement weighs against the image noise; 0 gives plain reprojection refinement.
        image_sigma_px: corner noise per coordinate; None estimates it from the PnP fits.
        check_poses: refuse degenerate pose sets and robot positions whose scale disagrees with
            the board's (metres, inches; leave True except in tests of the guards).
        progress: optional progress/cancel.
        max_uncertainty_mm / max_uncertainty_deg: tolerance on the estimated 1-sigma uncertainty
            of X (``Uncertainty.position_mm`` / ``rotation_deg``); above it the result is not
            acceptable (``problems`` says so).

    Returns:
        HandEyeResult with the chosen X, Y, every candidate side by side, the uncertainty of X and
        the ``problems`` (empty when acceptable).

    Raises:
        InputError for mismatched inputs, CalibrationError for degenerate poses, robot positions in
        the wrong unit, or no usable method.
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
    div = pose_diversity.assess(Tb, setup=setup)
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
    sigma_px = estimate_image_sigma(views, pnp_rms) if image_sigma_px is None else float(image_sigma_px)
    problem = _Problem(Tb, setup, views, camera, NoiseModel(sigma_px, pose_sigma_mm, pose_sigma_deg))
    report(progress, 0.1, "OpenCV initialisers")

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
            if not (np.isfinite(res.rms_px) and np.all(np.isfinite(Y))):
                c.note = f"{name}: gave residuals that are not numbers; discarded."
            else:
                c = Candidate(name, True, "", X, Y, res)
        c.seconds = time.perf_counter() - t0
        if c.ok:
            c.residuals.score, c.residuals.pose_rms_mm, c.residuals.pose_rms_deg = _score(problem, c.T_X, c.T_Y)
        else:
            notes.append(c.note)
        cands.append(c)
        report(progress, 0.1 + 0.4 * (k + 1) / max(1, len(methods)), f"{name} done")

    good = [c for c in cands if c.ok]
    if good:
        # A method whose residuals are far off the others' (e.g. Daniilidis near a 180 deg motion,
        # Andreff's translation) is marked failed: it stays in the table but is never used.
        best_score = min(c.residuals.score for c in good)
        for c in good:
            if c.residuals.score > ACCEPT_SCORE and c.residuals.score > FAR_OFF_FACTOR * best_score:
                c.ok = False
                c.note = (f"{c.method}: residuals {c.residuals.score / best_score:.0f}x those of the best method "
                          f"(score {c.residuals.score:.0f}); marked failed, not used.")
                notes.append(c.note)
        good = [c for c in cands if c.ok]
    if not good:
        raise CalibrationError(
            "No hand-eye method gave a usable result. " + " ".join(notes) +
            " Check that the pose format (--pose-format) and the angle units (degrees) match the controller, "
            "and that each image belongs to the pose on its row."
        )
    start = min(good, key=lambda c: c.residuals.score)
    # The scale check needs the rotations to agree (wrong unit, right convention); with a wrong
    # convention the rotation residuals are large and the score check below says so instead.
    rot_ok = start.residuals.rms_deg <= max(0.5, 10.0 * pose_sigma_deg)
    scale, scale_sigma, _ = position_scale(G, T_cb, start.T_X[:3, :3], max(2.0, 20.0 * pose_sigma_mm))
    scale_text = _scale_problem(scale, scale_sigma) if rot_ok else ""
    if scale_text and check_poses:
        raise CalibrationError("Nothing was computed: " + scale_text)
    report(progress, 0.55, f"Refining from {start.method}")
    t0 = time.perf_counter()
    X, Y, deltas, opt = problem.refine(start.T_X, start.T_Y)
    if np.all(np.isfinite(X)) and np.all(np.isfinite(Y)) and is_rotation(X[:3, :3]) and is_rotation(Y[:3, :3]):
        res = _residuals(X, Y, G, views, T_cb, camera)
        res.score, res.pose_rms_mm, res.pose_rms_deg = _score(problem, X, Y, deltas, float(opt.cost))
        refined = Candidate(f"refined (from {start.method})", True, "", X, Y, res, time.perf_counter() - t0)
    else:
        refined = Candidate("refined", False, "refined: did not converge to a valid transform; discarded.")
        notes.append(refined.note)
    cands.append(refined)
    report(progress, 0.95, "Residuals")
    best = min((c for c in cands if c.ok), key=lambda c: c.residuals.score)
    problems: list[str] = []
    d_best = deltas if best is refined else problem.solve_deltas(best.T_X, best.T_Y)[0]
    unc = estimate_uncertainty(problem, best.T_X, best.T_Y, d_best, best.residuals.score)
    if scale_text:
        problems.append(scale_text)
    if not (np.isfinite(best.residuals.score) and best.residuals.score <= ACCEPT_SCORE):
        problems.append(
            f"The residuals are {best.residuals.score:.0f}x what the image and robot noise explain (allowed "
            f"{ACCEPT_SCORE:.0f}x): check the pose format, that angles are in degrees and that each image belongs "
            "to its pose.")
    name_x = "T_flange_cam" if setup == "eye-in-hand" else "T_base_cam"
    if unc is None:
        if not problems:
            problems.append(f"The uncertainty of {name_x} could not be estimated (the pose set does not determine it), "
                            "so it cannot be trusted. Add poses with rotations about different tool axes.")
    elif (unc.position_mm > max_uncertainty_mm or unc.rotation_deg > max_uncertainty_deg) and not problems:
        # (with residuals far above the noise the uncertainty means nothing: that problem is reported alone)
        more = " ".join(div.hints[:2]) or ("Add poses with larger rotations (30 deg or more) about the tool X, Y and "
                                           "Z axes.")
        problems.append(
            f"The pose set leaves {name_x} too uncertain: +-{unc.position_mm:.2f} mm / +-{unc.rotation_deg:.3f} deg "
            f"(1 sigma) where at most {max_uncertainty_mm:.2f} mm / {max_uncertainty_deg:.3f} deg is accepted. "
            f"Rotate more between poses and add poses. {more}".strip())
    if best.residuals.score > ACCEPT_SCORE / 2:
        notes.append(
            f"The residuals are {best.residuals.score:.1f}x what the image and robot noise explain "
            f"(pose corrections {best.residuals.pose_rms_mm:.2f} mm / {best.residuals.pose_rms_deg:.3f} deg RMS). "
            "Check the pose format, that angles are in degrees, that each image belongs to its pose, "
            "and the robot's pose noise setting."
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
        image_sigma_px=sigma_px,
        pose_sigma_mm=pose_sigma_mm,
        pose_sigma_deg=pose_sigma_deg,
        notes=notes,
        uncertainty=unc,
        problems=problems,
        position_scale=scale,
    )
