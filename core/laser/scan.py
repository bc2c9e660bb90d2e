"""Scan assembly: profiles along the travel -> point cloud and regular height map.

Three ways to place each profile (mm):
- ``"encoder"``: the sensor moves along a straight line; frame i's profile is shifted by
  ``encoder_mm`` along ``travel_dir`` (default +y of the sensor frame, i.e. the light plane's
  normal: a scan perpendicular to the line). Scan frame = the sensor frame at encoder 0.
- ``"speed"``: as "encoder" with ``encoder_mm = speed_mm_s * t_s`` (constant speed).
- ``"robot"``: per-frame robot pose ``T_base_flange`` and the hand-eye ``T_flange_cam``:
  ``p_base = T_base_flange @ T_flange_cam @ p_cam``. Scan frame = the robot base.

Heights: the scan frame's z (sensor frame: "up" towards the camera side; robot: base z).
``ScanAssembler`` grows incrementally (live view); ``heightmap_from_points`` bins any cloud onto a
regular grid (mean per cell, NaN where empty).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.camera import apply_T
from core.errors import InputError
from core.laser.profile import Profile
from core.surface.heightmap import HeightMap

MODES = ("encoder", "speed", "robot")


@dataclass
class ScanAssembler:
    """Accumulates profiles into a point cloud in the scan frame (see the module docstring)."""

    T_cam_sensor: np.ndarray
    mode: str = "encoder"
    travel_dir: tuple[float, float, float] = (0.0, 1.0, 0.0)
    speed_mm_s: float | None = None
    T_flange_cam: np.ndarray | None = None
    max_points: int = 5_000_000
    _chunks: list[np.ndarray] = field(default_factory=list)
    _intensity: list[np.ndarray] = field(default_factory=list)
    _frames: list[int] = field(default_factory=list)
    n_profiles: int = 0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise InputError(f"Unknown scan mode '{self.mode}'; use one of {', '.join(MODES)}.")
        if self.mode == "speed" and not (self.speed_mm_s and self.speed_mm_s > 0):
            raise InputError("A constant-speed scan needs the travel speed in mm/s (> 0).")
        if self.mode == "robot" and self.T_flange_cam is None:
            raise InputError("A robot-pose scan needs the hand-eye calibration (T_flange_cam); calibrate hand-eye first.")
        d = np.asarray(self.travel_dir, float)
        self._dir = d / np.linalg.norm(d)

    def place(self, profile: Profile, meta: dict | None = None, t_s: float | None = None) -> np.ndarray:
        """The profile's points (N, 3) in the scan frame for a frame with ``meta`` / ``t_s``."""
        meta = meta or {}
        if self.mode == "robot":
            T = meta.get("T_base_flange")
            if T is None:
                raise InputError("This frame has no robot pose (T_base_flange); use an encoder or speed scan.")
            return apply_T(np.asarray(T, float) @ np.asarray(self.T_flange_cam, float), profile.points_cam)
        if self.mode == "speed":
            if t_s is None:
                t_s = meta.get("t_s")
            if t_s is None:
                raise InputError("A constant-speed scan needs the frame time.")
            s = float(self.speed_mm_s) * float(t_s)
        else:
            if meta.get("encoder_mm") is None:
                raise InputError("This frame has no encoder position (encoder_mm); use a speed scan instead.")
            s = float(meta["encoder_mm"])
        return profile.points_sensor + s * self._dir

    def add(self, profile: Profile, meta: dict | None = None, t_s: float | None = None, index: int | None = None) -> np.ndarray:
        """Place and store a profile; returns its scan-frame points."""
        p = self.place(profile, meta, t_s)
        if len(p):
            self._chunks.append(p)
            self._intensity.append(np.asarray(profile.intensity, float))
            self._frames.append(self.n_profiles if index is None else int(index))
            while sum(len(c) for c in self._chunks) > self.max_points and len(self._chunks) > 1:
                self._chunks.pop(0)
                self._intensity.pop(0)
                self._frames.pop(0)
        self.n_profiles += 1
        return p

    def cloud(self) -> np.ndarray:
        """(N, 3) mm, all stored points in the scan frame."""
        return np.vstack(self._chunks) if self._chunks else np.zeros((0, 3))

    def intensity(self) -> np.ndarray:
        return np.concatenate(self._intensity) if self._intensity else np.zeros(0)

    def heightmap(self, dx_mm: float, dy_mm: float | None = None) -> HeightMap:
        return heightmap_from_points(self.cloud(), dx_mm, dy_mm)

    def clear(self) -> None:
        self._chunks.clear()
        self._intensity.clear()
        self._frames.clear()
        self.n_profiles = 0


def heightmap_from_points(
    points: np.ndarray,
    dx_mm: float,
    dy_mm: float | None = None,
    x_range: tuple[float, float] | None = None,
    y_range: tuple[float, float] | None = None,
) -> HeightMap:
    """Regular grid of mean heights (z) of the points in each dx x dy cell (NaN where empty).

    Cell (i, j) covers x in [x0 + (j - 0.5) dx, x0 + (j + 0.5) dx), likewise in y, so grid nodes
    sit at ``x0 + j dx``; ``x0``/``y0`` are the ranges' lower ends (default: the points' extent).
    """
    p = np.asarray(points, float).reshape(-1, 3)
    dy_mm = dx_mm if dy_mm is None else dy_mm
    if not (dx_mm > 0 and dy_mm > 0):
        raise InputError("Height-map spacing must be > 0 mm.")
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) == 0:
        return HeightMap(np.full((1, 1), np.nan), dx_mm, dy_mm)
    x0, x1 = x_range if x_range else (float(p[:, 0].min()), float(p[:, 0].max()))
    y0, y1 = y_range if y_range else (float(p[:, 1].min()), float(p[:, 1].max()))
    nx = int(np.floor((x1 - x0) / dx_mm + 0.5)) + 1
    ny = int(np.floor((y1 - y0) / dy_mm + 0.5)) + 1
    if nx * ny > 50_000_000:
        raise InputError(f"The height map would have {nx} x {ny} cells; use a coarser spacing.")
    j = np.floor((p[:, 0] - x0) / dx_mm + 0.5).astype(np.int64)
    i = np.floor((p[:, 1] - y0) / dy_mm + 0.5).astype(np.int64)
    ok = (i >= 0) & (i < ny) & (j >= 0) & (j < nx)
    flat = i[ok] * nx + j[ok]
    s = np.bincount(flat, weights=p[ok, 2], minlength=nx * ny)
    c = np.bincount(flat, minlength=nx * ny)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.where(c > 0, s / np.maximum(c, 1), np.nan)
    return HeightMap(z.reshape(ny, nx), dx_mm, dy_mm, x0, y0, meta={"source": "laser scan", "count": c.reshape(ny, nx)})
