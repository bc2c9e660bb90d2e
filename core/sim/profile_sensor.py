"""The simulated line-structured-light profile sensor (camera + laser on the torch).

Sensor frame S (mm): origin where the laser sheet's centre plane meets the reference surface at
the stand-off distance; x across the weld (along the laser line), y along the travel, z up
(towards the emitter). The sheet is the plane y = 0 of S, emitted from (0, 0, laser_standoff).
The camera looks at the origin from behind the sheet (-y side) at ``triangulation_deg`` to the
sheet, with image columns along +x, so one profile point per image column.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.camera import CameraModel, apply_T, invert_T, look_at
from core.sim.laser import LaserSheet


@dataclass
class ProfileSensorRig:
    camera: CameraModel = field(default_factory=CameraModel.paper_default)
    camera_distance_mm: float = 150.0
    triangulation_deg: float = 45.0
    laser_standoff_mm: float = 150.0
    sheet_sigma_mm: float = 0.07
    laser_power: float = 1.2

    @property
    def T_sensor_cam(self) -> np.ndarray:
        """Camera pose in the sensor frame (T_sensor_cam, mm)."""
        a = np.deg2rad(self.triangulation_deg)
        eye = np.array([0.0, -self.camera_distance_mm * np.sin(a), self.camera_distance_mm * np.cos(a)])
        return look_at(eye, np.zeros(3), up=(0, 0, 1))

    @property
    def T_cam_sensor(self) -> np.ndarray:
        return invert_T(self.T_sensor_cam)

    def laser_in(self, T_frame_sensor: np.ndarray) -> LaserSheet:
        """The laser sheet expressed in another frame (e.g. the workpiece), given T_frame_sensor."""
        origin = apply_T(T_frame_sensor, np.array([0.0, 0.0, self.laser_standoff_mm]))
        normal = T_frame_sensor[:3, :3] @ np.array([0.0, 1.0, 0.0])
        return LaserSheet(origin, normal, self.sheet_sigma_mm, self.laser_power)

    def light_plane_cam(self) -> tuple[np.ndarray, float]:
        """Ground-truth light plane in the camera frame as (unit normal n, distance d): n . p = d (mm)."""
        T = self.T_cam_sensor
        n = T[:3, :3] @ np.array([0.0, 1.0, 0.0])
        d = float(n @ T[:3, 3])
        if d < 0:
            n, d = -n, -d
        return n, d
