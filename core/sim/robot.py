"""A virtual 6-axis-like welding robot carrying the Weldscope sensor on its flange.

No joint kinematics: the robot is a flange pose ``T_base_flange`` (mm) inside a reach shell,
which is what a controller reports and what calibration and scanning need. It carries

- the sensor camera at the ground-truth ``T_flange_cam`` (eye-in-hand),
- the laser light plane of the sensor, ground truth in the camera frame (``laser_plane_cam``),
- the torch, whose tip is the TCP at ``T_flange_tcp``.

Frames: base z up; at the "home" welding orientation the flange/tool z axis points down at the
work (tool z = -base z) and the tool x axis is the travel direction, so "behind the torch" is
tool -x. The default sensor sits behind the torch looking forward-down, its laser line lying
``laser_behind_mm`` (default 20 mm, the paper's first position) behind the torch tip on a plate
touching the tip.

Pose noise: ``reported_pose`` adds independent Gaussian noise to what the controller says —
each translation axis with sigma ``pose_noise_mm`` and a rotation vector whose three components
have sigma ``pose_noise_deg`` — while the true pose stays exact. This is how the hand-eye bars
("pose noise 0.1 mm / 0.02 deg") are simulated.

For the cell scene: ``VirtualRobot.path(start_mm, end_mm, speed_mm_s, rate_hz)`` gives the
programmed linear weld: TCP from ``start_mm`` to ``end_mm`` (base frame) at constant speed,
tool z down (tilted by ``travel_angle_deg`` push/drag and ``work_angle_deg``), tool x along the
travel; it returns a ``RobotPath`` with times (s), true flange poses and TCP positions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from core.camera import invert_T, make_T, rot_x, rot_y, rot_z
from core.errors import InputError


def perturb_pose(T: np.ndarray, rng: np.random.Generator, sigma_mm: float, sigma_deg: float) -> np.ndarray:
    """``T`` with Gaussian translation (sigma mm per axis) and rotation (sigma deg per rotvec component) noise.

    The rotation noise is applied in the flange frame (right-multiplied), as a controller's
    orientation error would be.
    """
    dr = rng.normal(0.0, math.radians(sigma_deg), 3) if sigma_deg > 0 else np.zeros(3)
    dt = rng.normal(0.0, sigma_mm, 3) if sigma_mm > 0 else np.zeros(3)
    R = T[:3, :3] @ cv2.Rodrigues(dr.reshape(3, 1))[0]
    return make_T(R, T[:3, 3] + dt)


def default_T_flange_tcp(torch_length_mm: float = 350.0) -> np.ndarray:
    """A straight torch: the tip ``torch_length_mm`` along the flange z axis, same orientation."""
    return make_T(np.eye(3), [0.0, 0.0, torch_length_mm])


def default_T_flange_cam(
    T_flange_tcp: np.ndarray | None = None,
    behind_mm: float = 90.0,
    above_tip_mm: float = 280.0,
    look_behind_mm: float = 20.0,
    lateral_mm: float = 8.0,
    roll_deg: float = 1.5,
) -> np.ndarray:
    """A typical seam-sensor mount: camera behind the torch, looking forward-down at the plate.

    The camera centre sits ``behind_mm`` behind the torch axis (tool -x), ``lateral_mm`` to the
    side, and ``above_tip_mm`` above the tip plane; its optical axis aims at the point
    ``look_behind_mm`` behind the tip on the tip plane; image x is across the seam. A small
    ``roll_deg`` keeps the mount from being exactly axis-aligned (as a real bracket is).
    """
    T_ft = default_T_flange_tcp() if T_flange_tcp is None else T_flange_tcp
    tip = T_ft[:3, 3]
    eye = tip + np.array([-behind_mm, lateral_mm, -above_tip_mm])
    target = tip + np.array([-look_behind_mm, 0.0, 0.0])
    z = target - eye
    z /= np.linalg.norm(z)
    # image x across the seam (tool +y), image y towards the torch-travel (completing the frame)
    x = np.cross(np.array([1.0, 0.0, 0.0]), z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.column_stack([x, y, z]) @ rot_z(math.radians(roll_deg))
    return make_T(R, eye)


def laser_plane_in_cam(T_flange_cam: np.ndarray, n_flange: np.ndarray, d_flange: float) -> tuple[np.ndarray, float]:
    """Plane n.p = d given in the flange frame, expressed in the camera frame (unit n, d in mm)."""
    n = np.asarray(n_flange, float)
    n = n / np.linalg.norm(n)
    T_cf = invert_T(T_flange_cam)
    n_c = T_cf[:3, :3] @ n
    # a point on the plane: p0 = d n (flange)
    p0_c = T_cf[:3, :3] @ (d_flange * n) + T_cf[:3, 3]
    return n_c, float(n_c @ p0_c)


@dataclass
class RobotPath:
    """A programmed robot path: time stamps (s), true flange poses (N, 4, 4) and TCP positions (N, 3), base frame, mm."""

    t_s: np.ndarray
    T_base_flange: np.ndarray
    tcp_mm: np.ndarray
    travel_dir: np.ndarray  #: unit travel direction in the base frame

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass
class VirtualRobot:
    """Virtual robot with the sensor on its flange (see the module docstring for frames).

    Attributes:
        T_flange_cam: ground-truth camera mount (mm).
        T_flange_tcp: ground-truth torch tip (TCP) on the flange (mm).
        laser_plane_flange: laser plane (unit normal n, offset d with n.p = d) in the flange frame.
        pose_noise_mm / pose_noise_deg: noise of the *reported* pose (sigma per axis).
        reach_min_mm / reach_max_mm: flange distance from the base origin the robot can reach.
        T_base_flange: the current true flange pose.
    """

    T_flange_cam: np.ndarray = field(default_factory=default_T_flange_cam)
    T_flange_tcp: np.ndarray = field(default_factory=default_T_flange_tcp)
    laser_plane_flange: tuple[np.ndarray, float] | None = None
    pose_noise_mm: float = 0.1
    pose_noise_deg: float = 0.02
    reach_min_mm: float = 250.0
    reach_max_mm: float = 1600.0
    T_base_flange: np.ndarray = field(default_factory=lambda: make_T(rot_y(math.pi), [900.0, 0.0, 700.0]))
    laser_behind_mm: float = 20.0
    laser_tilt_deg: float = 8.0

    def __post_init__(self) -> None:
        if self.laser_plane_flange is None:
            # Plane through the line x_tcp = -laser_behind_mm on the tip plane, tilted by
            # laser_tilt_deg about the tool y axis (so the line moves with stand-off, as on a
            # real triangulation sensor).
            tip = self.T_flange_tcp[:3, 3]
            a = math.radians(self.laser_tilt_deg)
            n = np.array([math.cos(a), 0.0, math.sin(a)])
            p = tip + np.array([-self.laser_behind_mm, 0.0, 0.0])
            self.laser_plane_flange = (n, float(n @ p))

    # ------------------------------------------------------------- truth
    @property
    def laser_plane_cam(self) -> tuple[np.ndarray, float]:
        """Laser plane (n, d), n.p = d, in the camera frame (truth)."""
        n, d = self.laser_plane_flange
        return laser_plane_in_cam(self.T_flange_cam, n, d)

    def T_base_cam(self, T_base_flange: np.ndarray | None = None) -> np.ndarray:
        T = self.T_base_flange if T_base_flange is None else T_base_flange
        return T @ self.T_flange_cam

    def T_base_tcp(self, T_base_flange: np.ndarray | None = None) -> np.ndarray:
        T = self.T_base_flange if T_base_flange is None else T_base_flange
        return T @ self.T_flange_tcp

    def flange_for_camera(self, T_base_cam: np.ndarray) -> np.ndarray:
        """Flange pose that puts the camera at ``T_base_cam``."""
        return T_base_cam @ invert_T(self.T_flange_cam)

    def flange_for_tcp(self, T_base_tcp: np.ndarray) -> np.ndarray:
        """Flange pose that puts the torch tip at ``T_base_tcp``."""
        return T_base_tcp @ invert_T(self.T_flange_tcp)

    # ------------------------------------------------------------- motion
    def check_reach(self, T_base_flange: np.ndarray) -> None:
        r = float(np.linalg.norm(T_base_flange[:3, 3]))
        if not (self.reach_min_mm <= r <= self.reach_max_mm) or T_base_flange[2, 3] < 0:
            raise InputError(
                f"The requested pose (flange at {T_base_flange[0, 3]:.0f}, {T_base_flange[1, 3]:.0f}, "
                f"{T_base_flange[2, 3]:.0f} mm) is outside the robot's reach "
                f"({self.reach_min_mm:.0f}-{self.reach_max_mm:.0f} mm from the base, above the floor)."
            )

    def move_to(self, T_base_flange: np.ndarray) -> None:
        """Move (instantly) to a true flange pose; raises InputError outside the reach."""
        T = np.asarray(T_base_flange, float)
        self.check_reach(T)
        self.T_base_flange = T.copy()

    def reported_pose(self, rng: np.random.Generator | None = None, T_base_flange: np.ndarray | None = None) -> np.ndarray:
        """What the controller reports: the true pose plus pose noise (none when rng is None)."""
        T = self.T_base_flange if T_base_flange is None else T_base_flange
        if rng is None:
            return T.copy()
        return perturb_pose(T, rng, self.pose_noise_mm, self.pose_noise_deg)

    def welding_orientation(
        self, travel_dir: np.ndarray, travel_angle_deg: float = 0.0, work_angle_deg: float = 0.0
    ) -> np.ndarray:
        """Tool orientation for welding along ``travel_dir`` (base frame, on a horizontal plate).

        Tool z points down at the work, tool x along the travel. ``travel_angle_deg`` tilts the
        torch about tool y (positive = push), ``work_angle_deg`` about tool x.
        """
        x = np.asarray(travel_dir, float).copy()
        x[2] = 0.0
        if np.linalg.norm(x) < 1e-9:
            raise InputError("The weld path must have a horizontal component (start and end differ in x or y).")
        x /= np.linalg.norm(x)
        z = np.array([0.0, 0.0, -1.0])
        y = np.cross(z, x)
        R = np.column_stack([x, y, z])
        return R @ rot_y(math.radians(travel_angle_deg)) @ rot_x(math.radians(work_angle_deg))

    def path(
        self,
        start_mm: np.ndarray,
        end_mm: np.ndarray,
        speed_mm_s: float = 5.0,
        rate_hz: float = 50.0,
        travel_angle_deg: float = 0.0,
        work_angle_deg: float = 0.0,
    ) -> RobotPath:
        """Programmed linear weld: TCP from ``start_mm`` to ``end_mm`` (base frame, mm).

        Args:
            speed_mm_s: travel speed (default 5 mm/s = the paper's 30 cm/min).
            rate_hz: pose samples per second (e.g. the camera frame rate).
            travel_angle_deg / work_angle_deg: torch tilts (see ``welding_orientation``).

        Returns:
            RobotPath with ``t_s`` (N,), true ``T_base_flange`` (N, 4, 4), ``tcp_mm`` (N, 3).
            Every pose is checked against the reach.
        """
        a = np.asarray(start_mm, float)
        b = np.asarray(end_mm, float)
        length = float(np.linalg.norm(b - a))
        if length <= 0 or speed_mm_s <= 0 or rate_hz <= 0:
            raise InputError("A weld path needs distinct start and end points and a positive speed and rate.")
        d = (b - a) / length
        R = self.welding_orientation(d, travel_angle_deg, work_angle_deg)
        n = int(math.floor(length / speed_mm_s * rate_hz)) + 1
        t = np.arange(n) / rate_hz
        tcp = a + np.outer(np.minimum(t * speed_mm_s, length), d)
        T_tcp = np.repeat(np.eye(4)[None], n, axis=0)
        T_tcp[:, :3, :3] = R
        T_tcp[:, :3, 3] = tcp
        T_f = T_tcp @ invert_T(self.T_flange_tcp)
        for T in (T_f[0], T_f[-1]):
            self.check_reach(T)
        return RobotPath(t, T_f, tcp, d)
