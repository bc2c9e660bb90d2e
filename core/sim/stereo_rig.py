"""The simulated weld-pool stereo rig of paper 002 (two synchronised colour cameras, 600x500 px).

World frame ("preset" frame of the dot-matrix calibration, paper 002 section 3), mm:

* the dot target lies in the plane ``y = const``: x and z span the target plane, **z up**
  (the paper's rows "above the red dot"), **x to the left as seen from the cameras** (the
  paper's columns "to the left of the red dot"), so (x, y, z) is right-handed with
  **+y along the stage motion, towards the cameras**;
* the origin is the red dot when the stage is at y = 0; the calibrated planes are
  y = -10.0 ... +10.0 mm (41 planes, 0.5 mm steps);
* a weld pool is a height field z = h(x, y) in this frame (the plate surface near z = 0), so
  ``core.sim.render.intersect_heightfield(rig.left, rig.T_left_world, h)`` renders it.

The cameras sit above and in front of the target (+y, +z), about 217 mm away, converging on
the origin with a 110 mm baseline along x; both look down by ~35 deg, so the vertical target
and a horizontal pool are both seen obliquely. Cameras: Basler acA2000-165uc-like (5.5 um
pixels, 600x500 px region of interest, 200 frames/s), 35 mm lens with mild barrel
distortion (~0.1 % at the corners) and a few px of principal-point offset, slightly
different per camera.

Stable API (used by the weld-pool reconstruction):
    rig = default_rig()
    uv_left, uv_right = rig.project(points_world)        # (N, 2) px each, distortion included
    P_left, P_right = rig.P_left, rig.P_right            # 3x4 ideal (undistorted) K [R | t]
    xyz = rig.triangulate_ideal(uv_left, uv_right)        # ground-truth-model triangulation
Transforms are ``T_to_from``: ``p_left = apply_T(rig.T_left_world, p_world)``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from core.camera import CameraModel, apply_T, invert_T, look_at

#: Nominal stereo frame rate of the paper's rig (frames/s).
NOMINAL_FPS = 200.0
#: Image size of the paper's rig (width, height) px.
IMAGE_SIZE = (600, 500)
#: Basler acA2000-165uc pixel pitch (um).
PIXEL_UM = 5.5
#: Lens focal length (mm) and aperture (f-number).
FOCAL_MM = 35.0
F_NUMBER = 5.6


@dataclass
class StereoRig:
    """Two calibrated-by-construction cameras and their poses in the preset world frame.

    Attributes:
        left, right: camera models (600x500 px, distortion included).
        T_left_world, T_right_world: 4x4 transforms world -> camera frame (mm).
        focus_distance_mm: distance along each optical axis at which the lenses are focused
            (the simulator's defocus blur grows away from it).
        f_number: lens aperture (sets the defocus blur).
    """

    left: CameraModel
    right: CameraModel
    T_left_world: np.ndarray
    T_right_world: np.ndarray
    focus_distance_mm: float = 217.0
    f_number: float = F_NUMBER
    name: str = "sim-pool-rig"
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.T_left_world = np.asarray(self.T_left_world, float).reshape(4, 4)
        self.T_right_world = np.asarray(self.T_right_world, float).reshape(4, 4)

    # ------------------------------------------------------------------ geometry
    @property
    def T_world_left(self) -> np.ndarray:
        return invert_T(self.T_left_world)

    @property
    def T_world_right(self) -> np.ndarray:
        return invert_T(self.T_right_world)

    @property
    def T_right_left(self) -> np.ndarray:
        """Left camera frame -> right camera frame (OpenCV stereoCalibrate's R, T)."""
        return self.T_right_world @ self.T_world_left

    @property
    def baseline_mm(self) -> float:
        return float(np.linalg.norm(self.T_world_left[:3, 3] - self.T_world_right[:3, 3]))

    def cameras(self) -> tuple[CameraModel, CameraModel]:
        return self.left, self.right

    def camera(self, side: str) -> CameraModel:
        return {"left": self.left, "right": self.right}[side]

    def T_cam_world(self, side: str) -> np.ndarray:
        return {"left": self.T_left_world, "right": self.T_right_world}[side]

    @staticmethod
    def _P(cam: CameraModel, T_cam_world: np.ndarray) -> np.ndarray:
        return cam.K @ T_cam_world[:3, :]

    @property
    def P_left(self) -> np.ndarray:
        """Ideal 3x4 projection K [R | t] of the left camera (world mm -> undistorted px)."""
        return self._P(self.left, self.T_left_world)

    @property
    def P_right(self) -> np.ndarray:
        """Ideal 3x4 projection K [R | t] of the right camera (world mm -> undistorted px)."""
        return self._P(self.right, self.T_right_world)

    # ------------------------------------------------------------------ projection
    def project(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project (N, 3) world points (mm) into both cameras: (uv_left, uv_right), (N, 2) px.

        Lens distortion is included (these are the pixels a detector finds in the images).
        """
        p = np.asarray(points_world, float).reshape(-1, 3)
        uv_l = self.left.project(apply_T(self.T_left_world, p))
        uv_r = self.right.project(apply_T(self.T_right_world, p))
        return uv_l, uv_r

    def depth(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame z (mm) of world points in the left and right cameras."""
        p = np.asarray(points_world, float).reshape(-1, 3)
        return apply_T(self.T_left_world, p)[:, 2], apply_T(self.T_right_world, p)[:, 2]

    def in_view(self, points_world: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        """(N,) bool: the point projects inside both images (``margin_px`` from the border)."""
        uv_l, uv_r = self.project(points_world)
        zl, zr = self.depth(points_world)
        ok = (zl > 0) & (zr > 0)
        for uv, cam in ((uv_l, self.left), (uv_r, self.right)):
            w, h = cam.size
            ok &= (uv[:, 0] >= margin_px) & (uv[:, 0] <= w - 1 - margin_px)
            ok &= (uv[:, 1] >= margin_px) & (uv[:, 1] <= h - 1 - margin_px)
        return ok

    def triangulate_ideal(self, uv_left: np.ndarray, uv_right: np.ndarray) -> np.ndarray:
        """Triangulate pixel pairs with the rig's TRUE model (ground truth; not a calibration).

        Undistorts both pixels with the true lens models, then takes the midpoint of the
        shortest segment between the two rays (exact for noiseless pairs). Returns (N, 3)
        world mm. Use ``core.calib.preset_stereo.PresetStereoCalibration.triangulate`` for
        the calibrated reconstruction.
        """
        uv_l = np.asarray(uv_left, float).reshape(-1, 2)
        uv_r = np.asarray(uv_right, float).reshape(-1, 2)
        o1 = self.T_world_left[:3, 3]
        o2 = self.T_world_right[:3, 3]
        d1 = self.left.rays(uv_l) @ self.T_world_left[:3, :3].T
        d2 = self.right.rays(uv_r) @ self.T_world_right[:3, :3].T
        w0 = o1 - o2
        a = np.einsum("ij,ij->i", d1, d1)
        b = np.einsum("ij,ij->i", d1, d2)
        c = np.einsum("ij,ij->i", d2, d2)
        d = d1 @ w0
        e = d2 @ w0
        den = a * c - b * b
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (b * e - c * d) / den
            t = (a * e - b * d) / den
        return 0.5 * ((o1 + s[:, None] * d1) + (o2 + t[:, None] * d2))

    def defocus_sigma_px(self, distance_mm: float, side: str = "left") -> float:
        """Gaussian sigma (px) of the lens blur for an object at ``distance_mm`` along the axis.

        Thin lens: blur-circle diameter c = A f / (s - f) * |d - s| / d with aperture
        A = f / N, focus distance s; sigma ~ c / 4 plus 0.5 px of residual optics blur.
        """
        cam = self.camera(side)
        f_px = cam.fx
        f_mm = FOCAL_MM
        s = self.focus_distance_mm
        d = max(float(distance_mm), f_mm * 1.01)
        c_mm = (f_mm / self.f_number) * f_mm / (s - f_mm) * abs(d - s) / d
        c_px = c_mm / (f_mm / f_px)
        return 0.5 + c_px / 4.0

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "left": self.left.to_dict(),
            "right": self.right.to_dict(),
            "T_left_world": self.T_left_world.tolist(),
            "T_right_world": self.T_right_world.tolist(),
            "focus_distance_mm": self.focus_distance_mm,
            "f_number": self.f_number,
        }

    @classmethod
    def from_dict(cls, d: dict) -> "StereoRig":
        return cls(
            CameraModel.from_dict(d["left"]), CameraModel.from_dict(d["right"]),
            np.array(d["T_left_world"], float), np.array(d["T_right_world"], float),
            float(d.get("focus_distance_mm", 217.0)), float(d.get("f_number", F_NUMBER)),
            d.get("name", "sim-pool-rig"),
        )


def default_rig(
    distance_mm: float = 217.0,
    baseline_mm: float = 110.0,
    elevation_deg: float = 35.0,
    lens: str = "brown",
) -> StereoRig:
    """The paper-002-like rig in the preset world frame (see the module docstring).

    Args:
        distance_mm: distance from each camera centre to the world origin (approximately).
        baseline_mm: distance between the camera centres, along world x.
        elevation_deg: how far the cameras look down (from the horizontal y axis).
        lens: "brown" (default): radial k1, k2 + tangential p1, p2, the 5-coefficient model
            classical calibration fits; "prism": the same plus thin-prism terms (s1..s4) and a
            slightly tilted sensor (tau_x, tau_y), i.e. a decentred lens and a tilted sensor
            that the usual 5-coefficient model cannot represent (paper 002's "prism
            distortion").
    """
    if lens not in ("brown", "prism"):
        raise ValueError(f"lens must be 'brown' or 'prism', not {lens!r}")
    el = np.deg2rad(elevation_deg)
    half = baseline_mm / 2.0
    r = np.sqrt(max(distance_mm**2 - half**2, 1.0))
    y_c, z_c = r * np.cos(el), r * np.sin(el)
    # Camera "left" is the one on the image-left side: world +x is to the left as seen from
    # the cameras, so the left camera sits at +x.
    eye_l = np.array([+half, y_c, z_c])
    eye_r = np.array([-half, y_c, z_c])
    target = np.zeros(3)
    T_world_l = look_at(eye_l, target, up=(0, 0, 1))
    T_world_r = look_at(eye_r, target, up=(0, 0, 1))
    left = CameraModel.from_sensor(
        FOCAL_MM, PIXEL_UM, IMAGE_SIZE,
        dist=np.array([-0.26, 0.9, 2.0e-4, -1.5e-4, 0.0]),
        principal_offset_px=(3.5, -2.0), camera_id="sim-pool-left",
    )
    right = CameraModel.from_sensor(
        FOCAL_MM * 1.003, PIXEL_UM, IMAGE_SIZE,
        dist=np.array([-0.22, 0.6, -1.2e-4, 2.5e-4, 0.0]),
        principal_offset_px=(-2.5, 4.0), camera_id="sim-pool-right",
    )
    if lens == "prism":
        # OpenCV 14-coefficient order: k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4 tau_x tau_y
        left.dist = np.concatenate([left.dist, [0, 0, 0, 0.020, -0.8, -0.015, 0.6, 0.004, -0.003]])
        right.dist = np.concatenate([right.dist, [0, 0, 0, -0.018, 0.5, 0.012, -0.7, -0.003, 0.004]])
    return StereoRig(left, right, invert_T(T_world_l), invert_T(T_world_r),
                     focus_distance_mm=float(np.linalg.norm(eye_l)), f_number=F_NUMBER,
                     name="sim-pool-rig" if lens == "brown" else "sim-pool-rig-prism")


def undistort_pixels(cam: CameraModel, uv: np.ndarray) -> np.ndarray:
    """Distorted pixels (N, 2) -> ideal (undistorted) pixels (N, 2) of the same camera."""
    xy = cam.normalize(uv)
    pts = cv2.convertPointsToHomogeneous(xy.astype(np.float64)).reshape(-1, 3)
    return (pts @ cam.K.T)[:, :2]
