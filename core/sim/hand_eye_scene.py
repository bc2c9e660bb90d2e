"""Scene "hand-eye": a calibration board fixed in the cell, the robot visiting a pose sequence.

The virtual robot (``core.sim.robot.VirtualRobot``) carries the sensor camera on its flange at a
ground-truth ``T_flange_cam``. The board (``calibration_targets`` spec, default
``chessboard_9x6_7mm``) lies flat on the table at ``T_base_board``. The robot starts with the
camera square to the board at a stand-off where the pattern fills about 60 % of the image, then
visits the requested moves of ``core.calib.pose_diversity.plan_requests`` (rotations about the
tool axes, pivoting about the board centre).

``render(index)`` shows pose ``(index // hold_frames) % n_poses`` (a robot that jogs through the
sequence by itself, for the live view); ``capture(k)`` renders pose k directly. Every Frame
carries ``meta["T_base_flange"]`` = the pose as the controller reports it (with pose noise,
fixed per pose) and ``meta["truth"]`` = {"T_flange_cam", "T_base_board", "T_base_flange"
(true), "corners_px", "pose_index", "T_flange_tcp"}.

The scene's ``controller`` answers the pose line protocol of ``core.calib.pose_source``
(``POSE?`` -> ``POSE,...`` of the current pose, in its configured format), in-process through
``controller.stream()`` or on a serial port with ``controller.serve(port)``.

``render_torch_offset()`` gives the last wizard step's image: the torch tip touching a plate,
the sensor's laser line on it; truth "behind_mm" (line distance behind the tip).
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from calibration_targets.spec import TargetSpec, find_target
from core.calib import pose_diversity
from core.calib.pose_source import FORMAT_REQUEST, REQUEST, LoopbackStream, format_pose_reply
from core.calib.robot_poses import check_format
from core.camera import CameraModel, apply_T, invert_T, make_T, rot_z
from core.frame import Frame
from core.sim.board import DEFAULT_SIM_TARGET, board_corners_px, pose_in_view, render_board
from core.sim.render import downsample, intersect_plane
from core.sim.robot import VirtualRobot, perturb_pose
from core.sim.scenes import register_scene
from core.sim.sensor import expose


class VirtualPoseController:
    """A controller that answers ``POSE?`` / ``FMT?`` with the robot's reported current pose."""

    def __init__(self, fmt: str = "kuka-abc") -> None:
        self.fmt = check_format(fmt)
        self.current: np.ndarray | None = None  #: the reported pose (set by the scene)
        self.busy: str = ""  #: when non-empty, answers ERR,<busy>
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def handle(self, line: str) -> str:
        cmd = line.strip().upper()
        if cmd == REQUEST:
            if self.busy:
                return f"ERR,{self.busy}"
            if self.current is None:
                return "ERR,no pose yet"
            return format_pose_reply(self.current, self.fmt)
        if cmd == FORMAT_REQUEST:
            return f"FMT,{self.fmt}"
        return f"ERR,unknown command {line.strip()[:20]}"

    def stream(self) -> LoopbackStream:
        """An in-process stream to this controller (for ``pose_source.query_pose``)."""
        return LoopbackStream(self.handle)

    def serve(self, port: Any) -> threading.Thread:
        """Answer requests arriving on an open pyserial port in a daemon thread until ``stop()``."""
        self._stop.clear()

        def run() -> None:
            buf = b""
            while not self._stop.is_set():
                try:
                    data = port.read(64)
                except Exception:  # noqa: BLE001 - the port went away: stop serving
                    return
                if not data:
                    continue
                buf += data
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    try:
                        port.write((self.handle(line.decode("ascii", errors="replace")) + "\n").encode("ascii"))
                    except Exception:  # noqa: BLE001
                        return

        self._thread = threading.Thread(target=run, name="virtual-pose-controller", daemon=True)
        self._thread.start()
        return self._thread

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None


def board_on_table(spec: TargetSpec, centre_base_mm=(850.0, 120.0, 0.0), yaw_deg: float = 12.0) -> np.ndarray:
    """T_base_board of a board lying face up on the table, pattern centre at ``centre_base_mm``.

    The board frame's +z points into the board (spec convention), i.e. down (-base z).
    """
    R = rot_z(math.radians(yaw_deg)) @ np.diag([1.0, -1.0, -1.0])
    c_board = spec.object_points().mean(axis=0)
    c = np.asarray(centre_base_mm, float)
    return make_T(R, c - R @ c_board)


@dataclass
class HandEyeScene:
    """See the module docstring. Construct with ``make_hand_eye_scene`` or ``make_scene("hand-eye")``."""

    camera: CameraModel
    spec: TargetSpec
    robot: VirtualRobot
    T_base_board: np.ndarray
    requests: list[pose_diversity.PoseRequest]
    T_true: list[np.ndarray]
    T_reported: list[np.ndarray]
    seed: int = 0
    hold_frames: int = 4
    read_noise_dn: float = 1.5
    blur_sigma_px: float = 0.6
    supersample: int = 2
    controller: VirtualPoseController = field(default_factory=VirtualPoseController)
    name: str = "hand-eye"
    nominal_fps: float = 2.0
    current: int = 0

    @property
    def n_poses(self) -> int:
        return len(self.T_true)

    def goto(self, k: int) -> None:
        """Move the robot to pose k (the controller then reports that pose)."""
        self.current = int(k) % self.n_poses
        self.robot.move_to(self.T_true[self.current])
        self.controller.current = self.T_reported[self.current]

    def T_cam_board(self, k: int) -> np.ndarray:
        return invert_T(self.T_true[k] @ self.robot.T_flange_cam) @ self.T_base_board

    def capture(self, k: int, frame_index: int | None = None) -> Frame:
        """Go to pose k and render its image (image noise seeded by the scene seed and the frame)."""
        self.goto(k)
        fi = k if frame_index is None else frame_index
        rng = np.random.default_rng([self.seed, 2, fi])
        Tcb = self.T_cam_board(k)
        img, truth = render_board(
            self.camera, Tcb, self.spec, rng=rng, supersample=self.supersample,
            read_noise_dn=self.read_noise_dn, blur_sigma_px=self.blur_sigma_px, background="room",
        )
        meta = {
            "source": "sim",
            "scene": self.name,
            "T_base_flange": self.T_reported[k].tolist(),
            "pose_index": k,
            "truth": {
                "T_flange_cam": self.robot.T_flange_cam.tolist(),
                "T_flange_tcp": self.robot.T_flange_tcp.tolist(),
                "T_base_board": self.T_base_board.tolist(),
                "T_base_flange": self.T_true[k].tolist(),
                "T_cam_board": Tcb.tolist(),
                "corners_px": truth["corners_px"].tolist(),
                "pose_index": k,
            },
        }
        return Frame(index=fi, t_s=fi / self.nominal_fps, image=img, meta=meta)

    def preview(self, k: int) -> np.ndarray:
        """The image pose k would give, without moving the robot (no state change; thread-safe to read)."""
        img, _ = render_board(
            self.camera, self.T_cam_board(k), self.spec, rng=np.random.default_rng([self.seed, 2, k]),
            supersample=self.supersample, read_noise_dn=self.read_noise_dn, blur_sigma_px=self.blur_sigma_px,
            background="room",
        )
        return img

    def render(self, index: int) -> Frame:
        k = (int(index) // max(1, self.hold_frames)) % self.n_poses
        return self.capture(k, frame_index=int(index))

    # ------------------------------------------------------------- torch-offset step
    def render_torch_offset(
        self,
        plate_offset_mm: float = 0.0,
        laser_sigma_mm: float = 0.15,
        laser_power: float = 0.9,
        plate_albedo: float = 0.35,
        index: int = 0,
    ) -> Frame:
        """Image of the sensor's laser line on a plate square to the torch, tip ``plate_offset_mm`` above it.

        Truth: ``behind_mm`` (distance of the line behind the tip on the torch's travel plane,
        tool -x), ``T_flange_cam``, ``T_flange_tcp``, ``plate_offset_mm``.
        """
        rob = self.robot
        T_tcp_plate = make_T(np.eye(3), [0.0, 0.0, plate_offset_mm])
        T_cam_plate = invert_T(rob.T_flange_cam) @ rob.T_flange_tcp @ T_tcp_plate
        x, y, valid = intersect_plane(self.camera, T_cam_plate, self.supersample)
        # Laser plane in the plate frame (= TCP frame shifted along z).
        n_f, d_f = rob.laser_plane_flange
        T_plate_flange = invert_T(rob.T_flange_tcp @ T_tcp_plate)
        n_p = T_plate_flange[:3, :3] @ n_f
        p0 = T_plate_flange[:3, :3] @ (d_f * n_f) + T_plate_flange[:3, 3]
        d_p = float(n_p @ p0)
        # Line on the plate: n_p[0] x + n_p[1] y = d_p (z = 0); distance in the plate plane.
        g = math.hypot(n_p[0], n_p[1])
        dist = (n_p[0] * x + n_p[1] * y - d_p) / g
        rng = np.random.default_rng([self.seed, 3, index])
        tex = 1.0 + 0.15 * downsample(rng.standard_normal(x.shape).astype(np.float32), 1)
        rad = 0.25 * plate_albedo * tex + laser_power * np.exp(-0.5 * (dist / laser_sigma_mm) ** 2)
        rad = np.where(valid, rad, 0.02).astype(np.float32)
        img = expose(downsample(rad, self.supersample), rng=rng, read_noise_dn=self.read_noise_dn, blur_sigma_px=0.8)
        behind = -d_p / n_p[0] if abs(n_p[0]) > 1e-12 else float("nan")  # x at y = 0
        meta = {
            "source": "sim",
            "scene": self.name,
            "truth": {
                "behind_mm": float(behind),
                "T_flange_cam": rob.T_flange_cam.tolist(),
                "T_flange_tcp": rob.T_flange_tcp.tolist(),
                "plate_offset_mm": float(plate_offset_mm),
            },
        }
        return Frame(index=index, t_s=0.0, image=img, meta=meta)


def make_hand_eye_scene(
    seed: int = 0,
    n_poses: int = 12,
    target: str | TargetSpec = DEFAULT_SIM_TARGET,
    camera: CameraModel | None = None,
    pose_noise_mm: float = 0.1,
    pose_noise_deg: float = 0.02,
    fill: float = 0.6,
    read_noise_dn: float = 1.5,
    blur_sigma_px: float = 0.6,
    controller_format: str = "kuka-abc",
    robot: VirtualRobot | None = None,
    requests: list[pose_diversity.PoseRequest] | None = None,
    hold_frames: int = 4,
    supersample: int = 2,
    recentre_mm: float = 15.0,
) -> HandEyeScene:
    """Build the hand-eye scene (see the module docstring).

    ``fill``: pattern width / image width at the start pose; ``supersample``: render samples per
    pixel axis (2 = anti-aliased edges; 1 is 4x faster, for GUI tests). ``recentre_mm``: a
    technician re-centres the board by hand after each move, so the robot does not pivot exactly
    about the board centre: every pose but the start is shifted by a random camera-frame offset
    (sigma ``recentre_mm`` per axis, seeded by ``seed``; halved until the board stays in view).
    0 gives exact pivots (the robot's translations then follow from its rotations, which makes a
    wrong position unit undetectable from the data).
    """
    spec = target if isinstance(target, TargetSpec) else find_target(target)
    cam = camera or CameraModel.paper_default()
    rob = robot or VirtualRobot(pose_noise_mm=pose_noise_mm, pose_noise_deg=pose_noise_deg)
    T_bb = board_on_table(spec)
    x0, y0, x1, y1 = spec.pattern_extent_mm()
    size = max((x1 - x0) / cam.width, (y1 - y0) / cam.height)
    dist = cam.fx * size / fill
    # Start: camera square to the board, board axes along the image axes, at `dist`.
    c_board = spec.object_points().mean(axis=0)
    T_cam0_board = make_T(np.eye(3), np.array([0.0, 0.0, dist]) - c_board)
    T_base_cam0 = T_bb @ invert_T(T_cam0_board)
    T_f0 = rob.flange_for_camera(T_base_cam0)
    pivot = apply_T(T_bb, c_board)
    reqs = requests if requests is not None else pose_diversity.plan_requests(n_poses)
    T_true, T_rep = [], []
    for r in reqs:
        T0 = pose_diversity.apply_request(T_f0, r, pivot)
        T_cb0 = invert_T(T0 @ rob.T_flange_cam) @ T_bb
        if not pose_in_view(cam, spec, T_cb0, border_px=4.0):
            raise ValueError(f"hand-eye scene: request {r.index + 1} {r.rot_deg} leaves the board out of view")
        T = T0
        if recentre_mm > 0 and any(r.rot_deg):
            off = np.random.default_rng([seed, 4, r.index]).normal(0.0, recentre_mm, 3)
            for _ in range(4):
                R_bc = (T0 @ rob.T_flange_cam)[:3, :3]
                T = T0.copy()
                T[:3, 3] += R_bc @ off  # the camera (and flange) shifted by `off` in the camera frame
                if pose_in_view(cam, spec, invert_T(T @ rob.T_flange_cam) @ T_bb, border_px=4.0):
                    break
                off = off / 2
            else:
                T = T0
        rob.check_reach(T)
        T_true.append(T)
        T_rep.append(perturb_pose(T, np.random.default_rng([seed, 1, r.index]), rob.pose_noise_mm, rob.pose_noise_deg))
    scene = HandEyeScene(
        camera=cam, spec=spec, robot=rob, T_base_board=T_bb, requests=list(reqs), T_true=T_true, T_reported=T_rep,
        seed=seed, hold_frames=hold_frames, read_noise_dn=read_noise_dn, blur_sigma_px=blur_sigma_px,
        controller=VirtualPoseController(controller_format), supersample=supersample,
    )
    scene.goto(0)
    return scene


@register_scene("hand-eye", "Robot with the sensor on its flange visiting a pose sequence over a fixed board")
def hand_eye_scene(seed: int = 0, **options: Any) -> HandEyeScene:
    return make_hand_eye_scene(seed=seed, **options)


def corner_observations(
    scene: HandEyeScene, corner_noise_px: float, rng: np.random.Generator, poses: list[int] | None = None
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Fast path without rendering: exact corner projections plus Gaussian noise (px per coordinate).

    Returns (reported T_base_flange per pose, image points (N, 2) per pose, object points (N, 3) mm).
    Used by the benchmark's noise sweeps and by the tests; the rendered path is ``capture``.
    """
    ks = list(range(scene.n_poses)) if poses is None else list(poses)
    obj = scene.spec.object_points()
    Tb, img, objs = [], [], []
    for k in ks:
        uv = board_corners_px(scene.camera, scene.T_cam_board(k), scene.spec)
        img.append(uv + rng.normal(0.0, corner_noise_px, uv.shape))
        Tb.append(scene.T_reported[k])
        objs.append(obj)
    return Tb, img, objs


# ----------------------------------------------------------------------------- eye-to-hand
@dataclass
class EyeToHandScene:
    """Eye-to-hand: the camera fixed in the cell at ``T_base_cam``, the board held by the flange at
    ``T_flange_board``; the robot turns the board through the requested moves in front of the camera.

    Same interface as ``HandEyeScene`` where the calibration needs it (``camera``, ``spec``,
    ``n_poses``, ``T_true``, ``T_reported``, ``T_cam_board(k)``, ``capture(k)``), so
    ``corner_observations`` works on it. ``capture(k)`` frames carry ``meta["T_base_flange"]`` (the
    reported pose) and ``meta["truth"]`` = {"T_base_cam", "T_flange_board", "T_base_flange" (true),
    "T_cam_board", "corners_px", "pose_index"}.
    """

    camera: CameraModel
    spec: TargetSpec
    T_base_cam: np.ndarray
    T_flange_board: np.ndarray
    requests: list[pose_diversity.PoseRequest]
    T_true: list[np.ndarray]
    T_reported: list[np.ndarray]
    pose_noise_mm: float = 0.1
    pose_noise_deg: float = 0.02
    seed: int = 0
    read_noise_dn: float = 1.5
    blur_sigma_px: float = 0.6
    supersample: int = 2
    name: str = "hand-eye-fixed-camera"

    @property
    def n_poses(self) -> int:
        return len(self.T_true)

    def T_cam_board(self, k: int) -> np.ndarray:
        return invert_T(self.T_base_cam) @ self.T_true[k] @ self.T_flange_board

    def capture(self, k: int) -> Frame:
        Tcb = self.T_cam_board(k)
        img, truth = render_board(
            self.camera, Tcb, self.spec, rng=np.random.default_rng([self.seed, 2, k]), supersample=self.supersample,
            read_noise_dn=self.read_noise_dn, blur_sigma_px=self.blur_sigma_px, background="room",
        )
        meta = {
            "source": "sim", "scene": self.name, "T_base_flange": self.T_reported[k].tolist(), "pose_index": k,
            "truth": {"T_base_cam": self.T_base_cam.tolist(), "T_flange_board": self.T_flange_board.tolist(),
                      "T_base_flange": self.T_true[k].tolist(), "T_cam_board": Tcb.tolist(),
                      "corners_px": truth["corners_px"].tolist(), "pose_index": k},
        }
        return Frame(index=k, t_s=float(k), image=img, meta=meta)


def make_eye_to_hand_scene(
    seed: int = 0,
    n_poses: int = 12,
    target: str | TargetSpec = DEFAULT_SIM_TARGET,
    camera: CameraModel | None = None,
    pose_noise_mm: float = 0.1,
    pose_noise_deg: float = 0.02,
    fill: float = 0.6,
    requests: list[pose_diversity.PoseRequest] | None = None,
    supersample: int = 2,
    recentre_mm: float = 15.0,
) -> EyeToHandScene:
    """A camera looking down at the cell from 900 mm, the board on a 40 mm bracket on the flange
    (tool pointing up at the camera), turned through the requested moves about the board centre.

    ``recentre_mm``: random shift of the board (and flange) per pose (sigma per axis, base frame),
    halved until the board stays in view, as for ``make_hand_eye_scene``.
    """
    from core.camera import look_at, rot_x

    spec = target if isinstance(target, TargetSpec) else find_target(target)
    cam = camera or CameraModel.paper_default()
    rob = VirtualRobot(pose_noise_mm=pose_noise_mm, pose_noise_deg=pose_noise_deg)
    T_base_cam = look_at([700.0, 300.0, 900.0], [700.0, 300.0, 0.0], up=(1, 0, 0))
    c_board = spec.object_points().mean(axis=0)
    T_flange_board = make_T(rot_x(math.pi) @ rot_z(0.2), [12.0, -8.0, 40.0]) @ make_T(np.eye(3), -c_board)
    x0, y0, x1, y1 = spec.pattern_extent_mm()
    dist = cam.fx * max((x1 - x0) / cam.width, (y1 - y0) / cam.height) / fill
    T_cam_board0 = make_T(np.eye(3), [0.0, 0.0, dist]) @ make_T(np.eye(3), -c_board)
    T_f0 = T_base_cam @ T_cam_board0 @ invert_T(T_flange_board)
    pivot = apply_T(T_base_cam @ T_cam_board0, c_board)
    reqs = requests if requests is not None else pose_diversity.plan_requests(n_poses)
    T_true, T_rep = [], []
    for r in reqs:
        T0 = pose_diversity.apply_request(T_f0, r, pivot)
        if not pose_in_view(cam, spec, invert_T(T_base_cam) @ T0 @ T_flange_board, border_px=4.0):
            raise ValueError(f"eye-to-hand scene: request {r.index + 1} {r.rot_deg} turns the board out of view")
        T = T0
        if recentre_mm > 0 and any(r.rot_deg):
            off = np.random.default_rng([seed, 4, r.index]).normal(0.0, recentre_mm, 3)
            for _ in range(4):
                T = T0.copy()
                T[:3, 3] += off
                if pose_in_view(cam, spec, invert_T(T_base_cam) @ T @ T_flange_board, border_px=4.0):
                    break
                off = off / 2
            else:
                T = T0
        rob.check_reach(T)
        T_true.append(T)
        T_rep.append(perturb_pose(T, np.random.default_rng([seed, 1, r.index]), pose_noise_mm, pose_noise_deg))
    return EyeToHandScene(camera=cam, spec=spec, T_base_cam=T_base_cam, T_flange_board=T_flange_board,
                          requests=list(reqs), T_true=T_true, T_reported=T_rep, pose_noise_mm=pose_noise_mm,
                          pose_noise_deg=pose_noise_deg, seed=seed, supersample=supersample)
