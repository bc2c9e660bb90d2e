"""Triangulation of matched pixel pairs, behind one interface (world frame of the preset
calibration, mm; see ``core.sim.stereo_rig`` for the frame).

Two implementations:

* ``PresetTriangulator`` (the product path): the dot-matrix lookup of paper 002 section 3,
  ``core.calib.preset_stereo.PresetStereoCalibration.triangulate_ex`` (Eq. 1-5). Its residual
  |P' - P''| (mm) at the reconstructed plane is the consistency of a match with the cameras.
* ``ModelTriangulator``: pinhole + distortion models with world poses; pixels are undistorted and
  triangulated with ``cv2.triangulatePoints`` on the ideal projection matrices; the residual is
  the distance between the two viewing rays (mm). ``RigTriangulator(rig)`` is this with the
  simulated rig's TRUE models (ground truth, the stand-in before a calibration exists, and the
  reference in tests and benchmarks); ``triangulator_for`` also wraps a classical stereo
  calibration (``core.calib.classical_stereo``).

Both also give the **reference-plane homography** ``H`` (left px -> right px) of a horizontal
plane z = z_ref (the plate): the pipeline pre-warps the right image with it so that both
images show the pool surface with the same local geometry (the rig's 29 deg vergence otherwise
shears the views against each other far beyond what a SURF descriptor tolerates), and the
height sensitivity ``parallax_px_per_mm`` (how far a point's right pixel moves, after the
pre-warp, per mm of height) converts pixel thresholds into heights.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from core.errors import CalibrationError


@dataclass
class TriangulatedPairs:
    """xyz (N, 3) world mm (NaN where invalid), valid (N,), residual_mm (N,) (NaN where invalid)."""

    xyz: np.ndarray
    valid: np.ndarray
    residual_mm: np.ndarray


class Triangulator(Protocol):
    name: str
    image_size: tuple[int, int]

    def triangulate(self, uv_left: np.ndarray, uv_right: np.ndarray) -> TriangulatedPairs: ...

    def plane_pairs(self, z_mm: float) -> tuple[np.ndarray, np.ndarray]: ...


def reference_homography(tri: "Triangulator", z_mm: float = 0.0) -> np.ndarray:
    """3x3 homography left px -> right px of the horizontal plane z = ``z_mm`` (world).

    Fitted (least squares, no RANSAC: the points are exact) to the pixel pairs of world points
    on that plane that the triangulator knows (``plane_pairs``). Raises CalibrationError when
    there are too few.
    """
    uv_l, uv_r = tri.plane_pairs(z_mm)
    if len(uv_l) < 8:
        raise CalibrationError(
            f"The stereo calibration '{tri.name}' covers too little of the plane z = {z_mm:g} mm "
            f"({len(uv_l)} points seen by both cameras) to pre-warp the images; recalibrate with the "
            "target covering the pool region."
        )
    H, _ = cv2.findHomography(uv_l.astype(np.float64), uv_r.astype(np.float64), 0)
    if H is None:
        raise CalibrationError(f"The plane z = {z_mm:g} mm of calibration '{tri.name}' gives no homography.")
    return H / H[2, 2]


def parallax_px_per_mm(tri: "Triangulator", H: np.ndarray, z_ref_mm: float = 0.0, dz_mm: float = 1.0) -> tuple[float, np.ndarray]:
    """Height sensitivity after the pre-warp: (px of parallax per mm of height, unit direction).

    Compares the plane z_ref + dz with the reference plane z_ref: right pixels of the upper
    plane mapped back through H^-1 move by dz * sensitivity along the (mean) epipolar direction.
    """
    uv_l, uv_r = tri.plane_pairs(z_ref_mm + dz_mm)
    if len(uv_l) < 4:
        return float("nan"), np.array([1.0, 0.0])
    back = cv2.perspectiveTransform(uv_r.reshape(-1, 1, 2).astype(np.float64), np.linalg.inv(H)).reshape(-1, 2)
    d = (back - uv_l) / dz_mm
    mean = np.median(d, axis=0)
    n = float(np.linalg.norm(mean))
    return n, (mean / n if n > 0 else np.array([1.0, 0.0]))


class PresetTriangulator:
    """Triangulation through the preset (dot-matrix) stereo calibration."""

    def __init__(self, calibration, name: str = "preset calibration") -> None:
        self.cal = calibration
        self.name = name
        self.image_size = tuple(int(s) for s in calibration.image_size)

    def triangulate(self, uv_left: np.ndarray, uv_right: np.ndarray) -> TriangulatedPairs:
        t = self.cal.triangulate_ex(np.asarray(uv_left, float), np.asarray(uv_right, float))
        return TriangulatedPairs(t.xyz, t.valid, t.residual_mm)

    def plane_pairs(self, z_mm: float) -> tuple[np.ndarray, np.ndarray]:
        """Pixel pairs of world points (x, y_p, z_mm) interpolated between the two dot rows
        around z = z_mm on every calibrated plane (dots are 1 pitch apart; the image of a 1 mm
        segment is straight to well below 0.01 px)."""
        cal = self.cal
        f = z_mm / cal.pitch_mm - cal.b_min
        b0 = int(np.floor(f))
        w = f - b0
        NB = cal.grid_shape[0]
        if b0 < 0 or b0 >= NB or (w > 0 and b0 + 1 >= NB):
            return np.zeros((0, 2)), np.zeros((0, 2))
        gl, gr = cal.grid_left, cal.grid_right
        if w > 1e-9:
            L = (1 - w) * gl[:, b0] + w * gl[:, b0 + 1]
            R = (1 - w) * gr[:, b0] + w * gr[:, b0 + 1]
        else:
            L, R = gl[:, b0], gr[:, b0]
        L, R = L.reshape(-1, 2), R.reshape(-1, 2)
        ok = np.all(np.isfinite(L), 1) & np.all(np.isfinite(R), 1)
        return L[ok], R[ok]


class ModelTriangulator:
    """Triangulation with pinhole + distortion camera models and their world poses: the
    simulated rig's TRUE models (ground truth) or a classical stereo calibration."""

    def __init__(self, left, right, T_left_world: np.ndarray, T_right_world: np.ndarray, name: str) -> None:
        from core.camera import invert_T

        self.left, self.right = left, right
        self.T_left_world = np.asarray(T_left_world, float)
        self.T_right_world = np.asarray(T_right_world, float)
        self.T_world_left = invert_T(self.T_left_world)
        self.T_world_right = invert_T(self.T_right_world)
        self.P_left = left.K @ self.T_left_world[:3, :]
        self.P_right = right.K @ self.T_right_world[:3, :]
        self.name = name
        self.image_size = tuple(left.size)

    @staticmethod
    def _ideal(cam, uv: np.ndarray) -> np.ndarray:
        xy = cam.normalize(uv)
        return xy @ cam.K[:2, :2].T + cam.K[:2, 2]

    def project(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        from core.camera import apply_T

        p = np.asarray(points_world, float).reshape(-1, 3)
        return (self.left.project(apply_T(self.T_left_world, p)), self.right.project(apply_T(self.T_right_world, p)))

    def triangulate(self, uv_left: np.ndarray, uv_right: np.ndarray) -> TriangulatedPairs:
        from core.camera import apply_T

        uv_l = np.asarray(uv_left, float).reshape(-1, 2)
        uv_r = np.asarray(uv_right, float).reshape(-1, 2)
        n = len(uv_l)
        if n == 0:
            return TriangulatedPairs(np.zeros((0, 3)), np.zeros(0, bool), np.zeros(0))
        il, ir = self._ideal(self.left, uv_l), self._ideal(self.right, uv_r)
        Xh = cv2.triangulatePoints(self.P_left, self.P_right, il.T.copy(), ir.T.copy())
        with np.errstate(divide="ignore", invalid="ignore"):
            xyz = (Xh[:3] / Xh[3]).T
        # residual: distance between the two viewing rays (mm)
        o1, o2 = self.T_world_left[:3, 3], self.T_world_right[:3, 3]
        d1 = self.left.rays(uv_l) @ self.T_world_left[:3, :3].T
        d2 = self.right.rays(uv_r) @ self.T_world_right[:3, :3].T
        c = np.cross(d1, d2)
        cn = np.linalg.norm(c, axis=1)
        res = np.abs(np.einsum("ij,ij->i", np.broadcast_to(o2 - o1, c.shape), c)) / np.maximum(cn, 1e-12)
        valid = np.all(np.isfinite(xyz), 1)
        safe = np.nan_to_num(xyz)
        valid &= (apply_T(self.T_left_world, safe)[:, 2] > 0) & (apply_T(self.T_right_world, safe)[:, 2] > 0)
        xyz[~valid] = np.nan
        return TriangulatedPairs(xyz, valid, np.where(valid, res, np.nan))

    def plane_pairs(self, z_mm: float) -> tuple[np.ndarray, np.ndarray]:
        g = np.mgrid[-20:20.01:1.0, -12:12.01:1.0].reshape(2, -1).T
        p = np.column_stack([g, np.full(len(g), z_mm)])
        uv_l, uv_r = self.project(p)
        ok = np.ones(len(p), bool)
        for uv, cam in ((uv_l, self.left), (uv_r, self.right)):
            w, h = cam.size
            ok &= (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
        return uv_l[ok], uv_r[ok]


def RigTriangulator(rig, name: str | None = None) -> ModelTriangulator:
    """Ground-truth triangulation with the simulated rig's true camera models."""
    return ModelTriangulator(rig.left, rig.right, rig.T_left_world, rig.T_right_world,
                             name or f"true model of {rig.name}")


def triangulator_for(calibration, name: str | None = None) -> Triangulator:
    """The triangulator of a preset (dot-matrix) or classical stereo calibration object."""
    if hasattr(calibration, "plane_pairs") and hasattr(calibration, "triangulate"):
        return calibration
    if hasattr(calibration, "grid_left"):
        return PresetTriangulator(calibration, name or "preset calibration")
    if hasattr(calibration, "T_right_left"):
        return ModelTriangulator(calibration.left, calibration.right, calibration.T_left_world,
                                 calibration.T_right_world, name or "classical stereo calibration")
    raise TypeError(f"not a stereo calibration: {type(calibration).__name__}")
