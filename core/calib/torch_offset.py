"""Where the laser line lies relative to the torch tip: distance behind the torch along the travel.

Paper 000 (section IV.B) mounts the line laser behind the torch and shows that this distance
decides the trade-off: far behind (20 mm) the roughness information lags; close to the pool
the arc light and the liquid metal spoil the stripe. The best place is the junction of the
semi-solidified and solidified weld. Weldscope measures the distance once after hand-eye
calibration and reports it, with the lag it implies at the travel speed.

Frames (mm): TCP frame = the torch tip, z along the torch axis towards the work, x = the travel
direction (tool x by default, configurable), so *behind* the torch is -x.

Measurement (``measure_torch_offset``): the torch tip touches a flat plate square to the torch
(or is held ``plate_offset_mm`` above it); the laser line's centre points in the image are
intersected, as camera rays, with the plate plane z_tcp = plate_offset_mm, using the hand-eye
``T_flange_cam`` and the torch ``T_flange_tcp``. The along-travel coordinate of those points is
the line position. No light-plane calibration is needed for this.

Prediction (``predict_torch_offset``): with a light-plane calibration (plane n.p = d in the
camera frame), the same number follows from the plane's intersection with the plate plane; the
wizard shows both when both are known (they agree when the calibrations agree).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from core.camera import CameraModel, invert_T
from core.errors import CalibrationError, InputError


@dataclass
class TorchOffset:
    """Laser-line position relative to the torch tip (TCP frame, mm).

    Attributes:
        behind_mm: distance of the line centre behind the tip along the travel (positive =
            behind, i.e. trailing the torch).
        lateral_mm: offset of the line centre across the travel (tool y) from the torch axis.
        angle_deg: angle of the line to the across-travel direction (0 = square to the seam).
        spread_mm: RMS distance of the points from their fitted line (straightness / noise).
        span_mm: length of the measured line on the plate.
        n_points: centre points used.
        lag_s: behind_mm / travel speed, when a speed was given.
        points_tcp_mm: the line points on the plate, TCP frame (N, 3).
    """

    behind_mm: float
    lateral_mm: float
    angle_deg: float
    spread_mm: float
    span_mm: float
    n_points: int
    lag_s: float | None = None
    points_tcp_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def to_dict(self) -> dict:
        return {
            "behind_mm": self.behind_mm,
            "lateral_mm": self.lateral_mm,
            "angle_deg": self.angle_deg,
            "spread_mm": self.spread_mm,
            "span_mm": self.span_mm,
            "n_points": self.n_points,
            "lag_s": self.lag_s,
        }


def _travel_axes(travel_dir_tcp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(travel_dir_tcp, float).copy()
    t[2] = 0.0
    if np.linalg.norm(t) < 1e-9:
        raise InputError("The travel direction must be across the torch axis (e.g. tool +X).")
    t /= np.linalg.norm(t)
    side = np.cross([0.0, 0.0, 1.0], t)
    return t, side


def line_points_on_plate(
    uv_px: np.ndarray,
    camera: CameraModel,
    T_flange_cam: np.ndarray,
    T_flange_tcp: np.ndarray,
    plate_offset_mm: float = 0.0,
) -> np.ndarray:
    """Intersect the camera rays through ``uv_px`` (N, 2) with the plate z_tcp = plate_offset_mm.

    Returns the points (M, 3) in the TCP frame (mm); rays parallel to the plate or hitting it
    behind the camera are dropped.
    """
    uv = np.asarray(uv_px, float).reshape(-1, 2)
    if len(uv) == 0:
        return np.zeros((0, 3))
    T_tcp_cam = invert_T(T_flange_tcp) @ T_flange_cam
    d = camera.rays(uv) @ T_tcp_cam[:3, :3].T
    o = T_tcp_cam[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (plate_offset_mm - o[2]) / d[:, 2]
    ok = np.isfinite(s) & (s > 0)
    return o + s[ok, None] * d[ok]


def summarise_line(points_tcp: np.ndarray, travel_dir_tcp=(1.0, 0.0, 0.0), speed_mm_s: float | None = None) -> TorchOffset:
    """Line position (behind, lateral, angle, spread) of plate points in the TCP frame."""
    p = np.asarray(points_tcp, float).reshape(-1, 3)
    if len(p) < 10:
        raise CalibrationError(
            f"Only {len(p)} laser-line points were found on the plate; at least 10 are needed. Check that the laser "
            "is on, the line is in the image and the plate is under the torch."
        )
    t, side = _travel_axes(np.asarray(travel_dir_tcp, float))
    a = p @ t  # along travel
    b = p @ side  # across travel
    A = np.column_stack([b - b.mean(), np.ones_like(b)])
    coef, *_ = np.linalg.lstsq(A, a, rcond=None)
    slope = float(coef[0])
    resid = a - (coef[0] * (b - b.mean()) + coef[1])
    spread = float(np.sqrt(np.mean(resid**2)) / math.sqrt(1 + slope * slope))
    # Position of the line where it crosses the torch's plane of travel (b = 0).
    along_at_axis = float(coef[1] + coef[0] * (0.0 - b.mean()))
    behind = -along_at_axis
    lag = behind / speed_mm_s if speed_mm_s and speed_mm_s > 0 else None
    return TorchOffset(
        behind_mm=behind,
        lateral_mm=float(b.mean()),
        angle_deg=math.degrees(math.atan(slope)),
        spread_mm=spread,
        span_mm=float(b.max() - b.min()),
        n_points=len(p),
        lag_s=lag,
        points_tcp_mm=p,
    )


def measure_torch_offset(
    uv_px: np.ndarray,
    camera: CameraModel,
    T_flange_cam: np.ndarray,
    T_flange_tcp: np.ndarray,
    travel_dir_tcp=(1.0, 0.0, 0.0),
    plate_offset_mm: float = 0.0,
    speed_mm_s: float | None = None,
) -> TorchOffset:
    """Laser-line position behind the torch tip from its centre points in one image.

    Args:
        uv_px: laser-line centre points (N, 2) px (e.g. ``core.laser.stripe.extract_stripe(...).uv``).
        camera: intrinsics; T_flange_cam: hand-eye result; T_flange_tcp: torch tip on the flange.
        travel_dir_tcp: travel direction in the TCP frame (default tool +X).
        plate_offset_mm: height of the tip above the plate along the torch axis (0 = touching).
        speed_mm_s: travel speed for the lag (the paper's 30 cm/min = 5 mm/s).
    """
    pts = line_points_on_plate(uv_px, camera, T_flange_cam, T_flange_tcp, plate_offset_mm)
    return summarise_line(pts, travel_dir_tcp, speed_mm_s)


def predict_torch_offset(
    plane_cam: tuple[np.ndarray, float],
    T_flange_cam: np.ndarray,
    T_flange_tcp: np.ndarray,
    travel_dir_tcp=(1.0, 0.0, 0.0),
    plate_offset_mm: float = 0.0,
) -> float:
    """Distance (mm) behind the tip where the light plane (n.p = d, camera frame) meets the plate.

    Evaluated on the torch's plane of travel (across-travel coordinate 0).
    """
    n_c, d_c = np.asarray(plane_cam[0], float), float(plane_cam[1])
    T_tcp_cam = invert_T(T_flange_tcp) @ T_flange_cam
    R, o = T_tcp_cam[:3, :3], T_tcp_cam[:3, 3]
    n = R @ n_c  # plane in the TCP frame: n . p = d_c + n . o
    d = d_c + n @ o
    t, _ = _travel_axes(np.asarray(travel_dir_tcp, float))
    # point p = s t + plate_offset z on the plane: s (n.t) + plate_offset n_z = d
    nt = float(n @ t)
    if abs(nt) < 1e-9:
        raise CalibrationError("The light plane is parallel to the travel direction; it does not cross the seam.")
    s = (d - plate_offset_mm * n[2]) / nt
    return -float(s)
