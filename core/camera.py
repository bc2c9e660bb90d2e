"""Camera model and rigid transforms.

Frames: the camera frame has +x to the image right, +y down, +z along the optical axis (mm).
Image coordinates (u, v) = (column, row) in px, origin at the centre of the top-left pixel.
Transforms are 4x4 homogeneous matrices named ``T_to_from`` (mm), so that
``p_to = T_to_from @ p_from``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np

from core.errors import CompatibilityError

#: Criteria for cv2.undistortPoints: the default 5 fixed iterations are poor at the corners.
UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)


# --------------------------------------------------------------------------- transforms
def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 transform from a 3x3 rotation and a translation (mm)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, float)
    T[:3, 3] = np.asarray(t, float).reshape(3)
    return T


def invert_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform."""
    R = T[:3, :3]
    t = T[:3, 3]
    return make_T(R.T, -R.T @ t)


def T_from_rvec_tvec(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """4x4 transform from an OpenCV Rodrigues vector (rad) and translation (mm)."""
    R, _ = cv2.Rodrigues(np.asarray(rvec, float).reshape(3, 1))
    return make_T(R, np.asarray(tvec, float).reshape(3))


def rvec_tvec_from_T(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV (rvec, tvec) of a 4x4 transform."""
    rvec, _ = cv2.Rodrigues(np.ascontiguousarray(T[:3, :3]))
    return rvec.reshape(3), T[:3, 3].copy()


def apply_T(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to an (..., 3) array of points (mm)."""
    p = np.asarray(points, float)
    return p @ T[:3, :3].T + T[:3, 3]


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], float)


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], float)


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], float)


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0, 0, 1)) -> np.ndarray:
    """T_world_cam for a camera at ``eye`` looking at ``target`` (world frame, mm).

    The camera's +z points at the target and its -y (image up) is as close to ``up`` as possible.
    """
    eye = np.asarray(eye, float)
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    up = np.asarray(up, float)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [0, 1, 0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_T(np.column_stack([x, y, z]), eye)


# --------------------------------------------------------------------------- camera
@dataclass
class CameraModel:
    """Pinhole camera with OpenCV distortion.

    Attributes:
        K: 3x3 camera matrix (px).
        dist: distortion coefficients in OpenCV order (k1, k2, p1, p2[, k3[, k4, k5, k6]]).
        size: image size (width, height) in px.
        camera_id: identity of the physical camera (serial number or a sim name).
    """

    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    size: tuple[int, int] = (1280, 1024)
    camera_id: str = "sim-cam-0"

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, float).reshape(3, 3)
        self.dist = np.asarray(self.dist, float).ravel()
        self.size = (int(self.size[0]), int(self.size[1]))

    # --- construction
    @classmethod
    def from_sensor(
        cls,
        focal_mm: float = 25.0,
        pixel_um: float = 5.2,
        size: tuple[int, int] = (1280, 1024),
        dist: np.ndarray | None = None,
        principal_offset_px: tuple[float, float] = (0.0, 0.0),
        camera_id: str = "sim-cam-0",
    ) -> "CameraModel":
        """Camera from lens focal length (mm), pixel pitch (um) and resolution (px)."""
        f = focal_mm / (pixel_um * 1e-3)
        w, h = size
        cx = (w - 1) / 2.0 + principal_offset_px[0]
        cy = (h - 1) / 2.0 + principal_offset_px[1]
        K = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1]], float)
        return cls(K, np.zeros(5) if dist is None else np.asarray(dist, float), size, camera_id)

    @classmethod
    def paper_default(cls) -> "CameraModel":
        """The papers' profile camera: 1280x1024, 5.2 um pixels, 25 mm lens, mild distortion."""
        return cls.from_sensor(
            25.0, 5.2, (1280, 1024), dist=np.array([-0.08, 0.12, 0.0004, -0.0003, 0.0]),
            principal_offset_px=(6.5, -4.0), camera_id="sim-cam-0",
        )

    # --- properties
    @property
    def width(self) -> int:
        return self.size[0]

    @property
    def height(self) -> int:
        return self.size[1]

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    def check_size(self, size: tuple[int, int], what: str = "image") -> None:
        """Raise CompatibilityError when ``size`` (w, h) differs from this camera's."""
        if tuple(int(s) for s in size) != self.size:
            raise CompatibilityError(
                f"The {what} is {size[0]}x{size[1]} px but the camera calibration was made for "
                f"{self.size[0]}x{self.size[1]} px. Use the calibration of this camera at this "
                "resolution, or recalibrate."
            )

    # --- projection
    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Project (N, 3) camera-frame points (mm) to distorted pixels (N, 2)."""
        p = np.asarray(points_cam, float).reshape(-1, 3)
        uv, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), self.K, self.dist)
        return uv.reshape(-1, 2)

    def normalize(self, uv: np.ndarray) -> np.ndarray:
        """Undistort pixels (N, 2) to normalised image coordinates (x/z, y/z), (N, 2)."""
        pts = np.asarray(uv, np.float64).reshape(-1, 1, 2)
        if pts.shape[0] == 0:
            return np.zeros((0, 2))
        xy = cv2.undistortPoints(pts, self.K, self.dist, criteria=UNDISTORT_CRITERIA)
        return xy.reshape(-1, 2)

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """Unit ray directions (N, 3) in the camera frame through distorted pixels (N, 2)."""
        xy = self.normalize(uv)
        d = np.column_stack([xy, np.ones(len(xy))])
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def ray_map(self, supersample: int = 1) -> np.ndarray:
        """Ray directions (z = 1, not unit) for every (sub-)pixel: (H*s, W*s, 3) float32.

        Sub-pixel samples sit at the centres of an s x s grid inside each pixel. Cached per
        supersampling factor, so the simulator renders at interactive rates.
        """
        cache = self.__dict__.setdefault("_ray_cache", {})
        key = (supersample, self.K.tobytes(), self.dist.tobytes(), self.size)
        if key not in cache:
            s = supersample
            w, h = self.size
            offs = (np.arange(s) + 0.5) / s - 0.5
            us = (np.arange(w)[:, None] + offs[None, :]).ravel()
            vs = (np.arange(h)[:, None] + offs[None, :]).ravel()
            uu, vv = np.meshgrid(us, vs)
            xy = self.normalize(np.column_stack([uu.ravel(), vv.ravel()]))
            d = np.empty((h * s, w * s, 3), np.float32)
            d[..., 0] = xy[:, 0].reshape(h * s, w * s)
            d[..., 1] = xy[:, 1].reshape(h * s, w * s)
            d[..., 2] = 1.0
            if len(cache) >= 3:  # keep a few factors (a scene may mix supersampled and plain renders)
                cache.pop(next(iter(cache)))
            cache[key] = d
        return cache[key]

    # --- serialisation (the calibration file adds residuals and provenance around this)
    def to_dict(self) -> dict:
        return {
            "camera_matrix": self.K.tolist(),
            "dist_coeffs": self.dist.tolist(),
            "image_size": list(self.size),
            "camera_id": self.camera_id,
        }

    @classmethod
    def from_dict(cls, d: dict) -> "CameraModel":
        return cls(
            np.array(d["camera_matrix"], float),
            np.array(d.get("dist_coeffs", [0, 0, 0, 0, 0]), float),
            tuple(d["image_size"]),
            d.get("camera_id", "unknown"),
        )
