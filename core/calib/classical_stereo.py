"""Classical model-based stereo calibration from the same dot-matrix images (the comparison).

The stepped target gives a non-coplanar 3-D calibration object: every indexed dot of every
plane, at world [a * pitch, y_p, b * pitch]. Because the planes differ by pure translation,
Zhang's plane-based initialisation is degenerate here (every view has the same rotation), so
each camera is calibrated as ONE view of a 3-D object:

1. DLT: a 3x4 projection matrix from all 3-D/2-D correspondences (normalised, SVD), decomposed
   into K, R, t (``cv2.decomposeProjectionMatrix``) as the initial guess;
2. ``cv2.calibrateCamera`` with ``CALIB_USE_INTRINSIC_GUESS`` refines K, the 5 distortion
   coefficients (k1, k2, p1, p2, k3) and the pose world -> camera;
3. ``cv2.stereoCalibrate`` with ``CALIB_FIX_INTRINSIC`` on the dots seen by both cameras gives
   R, T (left -> right);
4. triangulation: pixels are undistorted (``cv2.undistortPoints`` with a convergence criterion),
   ``cv2.triangulatePoints`` with P1 = [I | 0], P2 = [R | T] gives left-camera points, mapped to
   the world with the left pose.

File: versioned JSON ``{"schema_version": 1, "kind": "classical_stereo", ...}`` (docs/preset-stereo.md).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from core.calib.dots import PlaneDots
from core.camera import UNDISTORT_CRITERIA, CameraModel, T_from_rvec_tvec, apply_T, invert_T, make_T
from core.errors import CalibrationError, CompatibilityError, InputError

SCHEMA_VERSION = 1
KIND = "classical_stereo"


@dataclass
class ClassicalStereoCalibration:
    """Two camera models and their poses in the preset world frame.

    Attributes:
        left, right: intrinsics + distortion.
        T_left_world: world -> left camera (mm).
        T_right_left: left camera -> right camera (mm) from stereoCalibrate.
        rms_px: {"left": ..., "right": ..., "stereo": ...} reprojection RMS (px).
    """

    left: CameraModel
    right: CameraModel
    T_left_world: np.ndarray
    T_right_left: np.ndarray
    rms_px: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    @property
    def T_right_world(self) -> np.ndarray:
        return self.T_right_left @ self.T_left_world

    def triangulate(self, uv_left: np.ndarray, uv_right: np.ndarray) -> np.ndarray:
        """Pixel pairs (N, 2) + (N, 2) px -> (N, 3) world mm (linear triangulation)."""
        uv_l = np.asarray(uv_left, np.float64).reshape(-1, 2)
        uv_r = np.asarray(uv_right, np.float64).reshape(-1, 2)
        if len(uv_l) != len(uv_r):
            raise InputError(f"{len(uv_l)} left pixels but {len(uv_r)} right pixels; give them in pairs.")
        if len(uv_l) == 0:
            return np.zeros((0, 3))
        n1 = cv2.undistortPoints(uv_l.reshape(-1, 1, 2), self.left.K, self.left.dist, criteria=UNDISTORT_CRITERIA).reshape(-1, 2)
        n2 = cv2.undistortPoints(uv_r.reshape(-1, 1, 2), self.right.K, self.right.dist, criteria=UNDISTORT_CRITERIA).reshape(-1, 2)
        P1 = np.hstack([np.eye(3), np.zeros((3, 1))])
        P2 = self.T_right_left[:3, :]
        X = cv2.triangulatePoints(P1, P2, n1.T.copy(), n2.T.copy())
        p_left = (X[:3] / X[3]).T
        return apply_T(invert_T(self.T_left_world), p_left)

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict:
        return {"schema_version": SCHEMA_VERSION, "kind": KIND, "left": self.left.to_dict(), "right": self.right.to_dict(),
                "T_left_world": self.T_left_world.tolist(), "T_right_left": self.T_right_left.tolist(),
                "rms_px": dict(self.rms_px), "meta": self.meta}

    @classmethod
    def from_dict(cls, d: dict, source: str = "classical stereo calibration") -> "ClassicalStereoCalibration":
        if not isinstance(d, dict) or d.get("kind") != KIND or d.get("schema_version") != SCHEMA_VERSION:
            raise CompatibilityError(f"{source} is not a version-{SCHEMA_VERSION} classical stereo calibration.")
        try:
            return cls(CameraModel.from_dict(d["left"]), CameraModel.from_dict(d["right"]),
                       np.array(d["T_left_world"], float), np.array(d["T_right_left"], float),
                       dict(d.get("rms_px", {})), dict(d.get("meta", {})))
        except (KeyError, TypeError, ValueError) as exc:
            raise CompatibilityError(f"{source}: malformed field ({exc!r}).") from None

    def save(self, path: str | Path) -> Path:
        from core.io.atomic import write_json_atomic

        return write_json_atomic(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> "ClassicalStereoCalibration":
        path = Path(path)
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise InputError(f"Classical stereo calibration {path} does not exist.") from None
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(f"Classical stereo calibration {path} cannot be read: {exc}.") from None
        return cls.from_dict(d, source=str(path))


def _object_points(planes_y: Sequence[float], dots: Sequence[PlaneDots], pitch: float):
    obj, img, keys = [], [], []
    for y, d in zip(planes_y, dots):
        if len(d.index) == 0:
            continue
        obj.append(np.column_stack([d.index[:, 0] * pitch, np.full(len(d.index), y), d.index[:, 1] * pitch]))
        img.append(d.uv)
        keys.extend((float(y), int(a), int(b)) for a, b in d.index)
    if not obj:
        return np.zeros((0, 3)), np.zeros((0, 2)), []
    return np.concatenate(obj), np.concatenate(img), keys


def dlt_projection(obj: np.ndarray, img: np.ndarray) -> np.ndarray:
    """3x4 projection matrix by the normalised direct linear transform (>= 6 non-coplanar points)."""
    def norm_T(p):
        c = p.mean(0)
        s = np.sqrt(2 if p.shape[1] == 2 else 3) / np.mean(np.linalg.norm(p - c, axis=1))
        T = np.eye(p.shape[1] + 1)
        T[:-1, :-1] *= s
        T[:-1, -1] = -s * c
        return T

    T3, T2 = norm_T(obj), norm_T(img)
    X = (np.column_stack([obj, np.ones(len(obj))]) @ T3.T)
    x = (np.column_stack([img, np.ones(len(img))]) @ T2.T)
    n = len(X)
    A = np.zeros((2 * n, 12))
    A[0::2, 0:4] = X
    A[0::2, 8:12] = -x[:, 0:1] * X
    A[1::2, 4:8] = X
    A[1::2, 8:12] = -x[:, 1:2] * X
    _, _, Vt = np.linalg.svd(A, full_matrices=False)
    Pn = Vt[-1].reshape(3, 4)
    return np.linalg.inv(T2) @ Pn @ T3


def _calibrate_one(obj: np.ndarray, img: np.ndarray, size: tuple[int, int], side: str):
    if len(obj) < 20:
        raise CalibrationError(f"{side} camera: only {len(obj)} dots; the classical calibration needs many more.")
    if np.ptp(obj[:, 1]) <= 0:
        raise CalibrationError(f"{side} camera: all dots lie in one plane; the 3-D calibration needs several stage planes.")
    P = dlt_projection(obj, img)
    K0, R0, c0, *_ = cv2.decomposeProjectionMatrix(P)
    K0 = K0 / K0[2, 2]
    if K0[0, 0] < 0:  # decomposition sign ambiguity
        K0 = K0 @ np.diag([-1, -1, 1])
        R0 = np.diag([-1, -1, 1]) @ R0
    K0[0, 1] = 0.0
    c = (c0[:3] / c0[3]).ravel()
    rvec0, _ = cv2.Rodrigues(R0)
    tvec0 = -R0 @ c
    flags = cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_USE_EXTRINSIC_GUESS if hasattr(cv2, "CALIB_USE_EXTRINSIC_GUESS") else cv2.CALIB_USE_INTRINSIC_GUESS
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
        [obj.astype(np.float32)], [img.astype(np.float32).reshape(-1, 1, 2)], size, K0.copy(), np.zeros(5),
        rvecs=[rvec0.reshape(3, 1)], tvecs=[tvec0.reshape(3, 1)], flags=flags, criteria=crit)
    return float(rms), K, dist.ravel(), T_from_rvec_tvec(rvecs[0], tvecs[0])


def calibrate_classical_stereo(
    planes_y_mm: Sequence[float],
    left: Sequence[PlaneDots],
    right: Sequence[PlaneDots],
    pitch_mm: float,
    image_size: tuple[int, int],
    camera_ids: dict | None = None,
) -> ClassicalStereoCalibration:
    """calibrateCamera (each camera, one 3-D view) + stereoCalibrate from the indexed dots."""
    if not (len(planes_y_mm) == len(left) == len(right)):
        raise InputError("Classical stereo: one left and one right dot set per plane are needed.")
    ids = camera_ids or {}
    size = (int(image_size[0]), int(image_size[1]))
    ol, il, kl = _object_points(planes_y_mm, left, pitch_mm)
    orr, ir, kr = _object_points(planes_y_mm, right, pitch_mm)
    rms_l, K1, d1, T1 = _calibrate_one(ol, il, size, "left")
    rms_r, K2, d2, T2 = _calibrate_one(orr, ir, size, "right")
    # dots seen by both cameras, same order
    pos_r = {k: i for i, k in enumerate(kr)}
    pairs = [(i, pos_r[k]) for i, k in enumerate(kl) if k in pos_r]
    if len(pairs) < 20:
        raise CalibrationError(f"Only {len(pairs)} dots are seen by both cameras; the stereo calibration needs many more.")
    i1 = np.array([p[0] for p in pairs])
    i2 = np.array([p[1] for p in pairs])
    T_rl0 = T2 @ invert_T(T1)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    out = cv2.stereoCalibrate(
        [ol[i1].astype(np.float32)], [il[i1].astype(np.float32).reshape(-1, 1, 2)],
        [ir[i2].astype(np.float32).reshape(-1, 1, 2)], K1, d1, K2, d2, size,
        R=T_rl0[:3, :3].copy(), T=T_rl0[:3, 3].reshape(3, 1).copy(),
        flags=cv2.CALIB_FIX_INTRINSIC, criteria=crit)
    rms_s, R, T = float(out[0]), out[5], out[6]
    left_cam = CameraModel(K1, d1, size, ids.get("left", "unknown"))
    right_cam = CameraModel(K2, d2, size, ids.get("right", "unknown"))
    return ClassicalStereoCalibration(left_cam, right_cam, T1, make_T(R, T.ravel()),
                                      {"left": rms_l, "right": rms_r, "stereo": rms_s},
                                      {"n_dots_left": int(len(ol)), "n_dots_right": int(len(orr)), "n_common": int(len(pairs)),
                                       "method": "DLT init + cv2.calibrateCamera (one 3-D view) + cv2.stereoCalibrate (fixed intrinsics)"})
