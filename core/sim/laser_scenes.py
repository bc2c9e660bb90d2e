"""Laser-line test scenes with exact ground truth.

- ``synthetic_stripe``: an analytic Gaussian stripe image (pixel-integrated across the line,
  supersampled along it) with a known centre per column, read + shot noise, speckle, gaps,
  saturation and a doubled reflection: the stripe detector's own test bed.
- scene ``light-plane``: the profile sensor of ``core.sim.profile_sensor`` looking at a
  chessboard at several poses, each as a laser-off / laser-on pair, with the exact light
  plane, board poses and stripe line in the truth.
- scene ``concave``: the paper-000 "standard concave workpiece": a plate with circular-arc
  grooves of widths 3, 5, 7, 9, 11, 13, 15 mm running along the travel, scanned groove by
  groove by the profile sensor (paper camera, laser at 45 deg).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import cv2
import numpy as np
from scipy.special import erf

# =========================================================================== synthetic stripes


@dataclass
class SyntheticStripe:
    image: np.ndarray           #: (H, W) uint8
    v_true: np.ndarray          #: (W,) true centre row per column, NaN where there is no stripe
    sigma_px: np.ndarray        #: (W,) true stripe sigma across the line (px)
    saturated: np.ndarray       #: (W,) bool, the stripe peak clips in this column
    reflection_v: np.ndarray    #: (W,) centre row of the reflection, NaN where none


def synthetic_stripe(
    width: int = 1280,
    height: int = 1024,
    rng: np.random.Generator | None = None,
    centre: Callable[[np.ndarray], np.ndarray] | None = None,
    sigma_px: float | Callable[[np.ndarray], np.ndarray] = 2.0,
    amplitude_dn: float = 160.0,
    background_dn: float = 12.0,
    read_noise_dn: float = 2.5,
    full_well_e: float = 10000.0,
    speckle: float = 0.2,
    speckle_grain_px: float = 1.0,
    gaps: Sequence[tuple[int, int]] = (),
    reflection: tuple[float, float, int, int] | None = None,
    background_texture_dn: float = 0.0,
    supersample_u: int = 4,
) -> SyntheticStripe:
    """Render an analytic laser stripe.

    The stripe is ``A exp(-d^2 / (2 sigma^2))`` in the perpendicular distance d from the centre
    curve ``v = centre(u)`` (default: a gentle wave around the middle row), integrated exactly
    over each pixel across the line (erf) and averaged over ``supersample_u`` samples along it.
    Speckle multiplies the laser light by ``1 + speckle * n`` with n a unit-variance random field
    of correlation ``speckle_grain_px``. Columns in ``gaps`` ([u0, u1) ranges) have no stripe.
    ``reflection = (offset_px, ratio, u0, u1)`` adds a second, dimmer stripe ``offset_px`` below
    the first in columns [u0, u1). Shot noise (``full_well_e`` electrons at 255 DN) and read
    noise are Gaussian; the result is rounded and clipped to 0..255 (saturation).
    """
    rng = rng or np.random.default_rng(0)
    if centre is None:
        v0 = 0.5 * (height - 1)
        centre = lambda u: v0 + 0.12 * height * np.sin(2 * np.pi * u / (1.3 * width)) + 0.02 * (u - width / 2)  # noqa: E731
    sig = sigma_px if callable(sigma_px) else (lambda u, s=float(sigma_px): np.full(np.shape(u), s))
    s = supersample_u
    us = (np.arange(width)[:, None] + (np.arange(s) + 0.5) / s - 0.5).ravel()  # (W*s,)
    c = centre(us)
    dc = np.gradient(c, us)
    sig_col = sig(us) * np.sqrt(1 + dc * dc)  # the perpendicular profile seen along a column
    # exact integral over the pixel rows [v - 0.5, v + 0.5] of A exp(-(y-c)^2/(2 s_col^2)) * (peak scale)
    # (peak amplitude A refers to the perpendicular profile; along the column the peak is the same)
    v = np.arange(height, dtype=np.float64)[:, None]
    k = np.sqrt(2.0) * sig_col[None, :]
    prof = 0.5 * np.sqrt(2 * np.pi) * sig_col[None, :] * (erf((v + 0.5 - c[None, :]) / k) - erf((v - 0.5 - c[None, :]) / k))
    lines = [prof]
    refl_v = np.full(width, np.nan)
    if reflection is not None:
        off, ratio, r0, r1 = reflection
        in_r = (us >= r0 - 0.5) & (us < r1 - 0.5)
        c2 = c + off
        prof2 = 0.5 * np.sqrt(2 * np.pi) * sig_col[None, :] * (erf((v + 0.5 - c2[None, :]) / k) - erf((v - 0.5 - c2[None, :]) / k))
        lines.append(ratio * prof2 * in_r[None, :])
        refl_v[r0:r1] = centre(np.arange(r0, r1, dtype=float)) + off
    laser = sum(lines) * amplitude_dn  # (H, W*s)
    laser = laser.reshape(height, width, s).mean(axis=2)
    present = np.ones(width, bool)
    for g0, g1 in gaps:
        present[g0:g1] = False
    laser[:, ~present] = 0.0
    if speckle > 0:
        n = rng.standard_normal((height, width)).astype(np.float32)
        if speckle_grain_px > 0:
            n = cv2.GaussianBlur(n, (0, 0), speckle_grain_px / 3.33)  # correlation FWHM = grain
            n /= max(float(n.std()), 1e-9)
        laser = laser * np.clip(1 + speckle * n, 0, None)
    bg = np.full((height, width), background_dn, np.float32)
    if background_texture_dn > 0:
        t = cv2.GaussianBlur(rng.standard_normal((height, width)).astype(np.float32), (0, 0), 6.0)
        bg = bg + background_texture_dn * t / max(float(t.std()), 1e-9)
    img = bg + laser
    if full_well_e > 0:
        e = np.clip(img, 0, None) / 255.0 * full_well_e
        img = (e + rng.standard_normal(img.shape).astype(np.float32) * np.sqrt(e)) / full_well_e * 255.0
    img = img + rng.standard_normal(img.shape).astype(np.float32) * read_noise_dn
    peak_clean = (bg + amplitude_dn * (1 + 2 * speckle)).max(axis=0)
    out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    uc = np.arange(width, dtype=np.float64)
    v_true = centre(uc)
    v_true = np.where(present & (v_true >= 0) & (v_true <= height - 1), v_true, np.nan)
    sat = present & (peak_clean >= 255)
    return SyntheticStripe(out, v_true, sig(uc), sat, refl_v)


# =========================================================================== light-plane scene
def sim_plane_target():
    """The small chessboard of the light-plane scene: 9 x 6 inner corners, 3 mm squares (fits the
    paper camera's 40 x 32 mm field at 150 mm with room to tilt)."""
    from calibration_targets.spec import TargetSpec

    return TargetSpec(kind="chessboard", cols=9, rows=6, square_mm=3.0, margin_mm=3.0, name="chessboard_9x6_3mm_sim",
                      description="light-plane scene board (simulator)")


def _line_on_pattern_mm(T_cam_board: np.ndarray, plane_n: np.ndarray, plane_d: float,
                        extent: tuple[float, float, float, float]) -> float:
    """Length (mm) of the segment where the light plane crosses the pattern rectangle of a board."""
    R, t = T_cam_board[:3, :3], T_cam_board[:3, 3]
    # plane in board coordinates: (R^T n) . p = d - n . t
    nb = R.T @ plane_n
    db = plane_d - plane_n @ t
    a, b = nb[0], nb[1]
    x0, y0, x1, y1 = extent
    pts = []
    if abs(b) > 1e-9:
        for x in (x0, x1):
            y = (db - a * x) / b
            if y0 <= y <= y1:
                pts.append((x, y))
    if abs(a) > 1e-9:
        for y in (y0, y1):
            x = (db - b * y) / a
            if x0 <= x <= x1:
                pts.append((x, y))
    if len(pts) < 2:
        return 0.0
    p = np.array(pts)
    return float(np.max(np.linalg.norm(p[:, None] - p[None], axis=2)))


def light_plane_poses(rig, spec, n: int, rng: np.random.Generator, depth_mm: tuple[float, float] = (-12.0, 12.0),
                      tilt_deg: tuple[float, float] = (8.0, 35.0), max_tries: int = 5000) -> list[np.ndarray]:
    """``n`` board poses T_cam_board in front of the profile sensor, each fully in view with the
    laser line crossing at least half of the pattern, at depths ``depth_mm`` about the sensor
    origin (along the optical axis) and tilts ``tilt_deg`` about random in-plane axes."""
    from core.sim.board import pose_from_params, pose_in_view

    cam = rig.camera
    n_pl, d_pl = rig.light_plane_cam()
    centre_dist = float(np.linalg.norm(rig.T_cam_sensor[:3, 3]))
    ext = spec.pattern_extent_mm()
    width = ext[2] - ext[0]
    out: list[np.ndarray] = []
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > max_tries:
            raise ValueError(f"could place only {len(out)} of {n} light-plane board poses")
        d = centre_dist + rng.uniform(*depth_mm)
        cx = cam.K[0, 2] + rng.uniform(-0.12, 0.12) * cam.width
        cy = cam.K[1, 2] + rng.uniform(-0.12, 0.12) * cam.height
        T = pose_from_params(cam, spec, d, (cx, cy), np.deg2rad(rng.uniform(*tilt_deg)), rng.uniform(0, 2 * np.pi),
                             np.deg2rad(rng.uniform(-20, 20)))
        if not pose_in_view(cam, spec, T, border_px=12.0):
            continue
        if _line_on_pattern_mm(T, n_pl, d_pl, ext) < 0.5 * width:
            continue
        out.append(T)
    return out


class LightPlaneScene:
    """Scene "light-plane": the profile sensor's camera and laser, a chessboard at several poses.

    Frame ``2k`` is pose k with the laser off, frame ``2k + 1`` the same pose with the laser on
    (the board stays visible under the line, so either one image or the pair can be used).
    ``Frame.meta``: ``laser_on``, ``pose_index``, ``truth`` = {``T_cam_board`` (4x4 mm),
    ``light_plane`` {``normal``, ``distance_mm``} (camera frame), ``target`` (spec dict)}.
    A wall 40 mm behind the board catches the rest of the line, as a real background would.
    """

    def __init__(self, rig=None, spec=None, n_poses: int = 8, seed: int = 0, read_noise_dn: float = 2.0,
                 speckle_contrast: float = 0.35, board_light: float = 0.32, laser_power: float = 0.6,
                 wall: bool = True, name: str = "light-plane") -> None:
        from core.sim.profile_sensor import ProfileSensorRig

        self.rig = rig or ProfileSensorRig(laser_power=laser_power)
        self.camera = self.rig.camera
        self.spec = spec or sim_plane_target()
        self.name = name
        self.nominal_fps = 2.0
        self.seed = seed
        self.read_noise_dn = read_noise_dn
        self.speckle_contrast = speckle_contrast
        self.board_light = board_light
        self.wall = wall
        self.poses = light_plane_poses(self.rig, self.spec, n_poses, np.random.default_rng(seed))
        self.n_frames = 2 * len(self.poses)
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    @property
    def light_plane(self) -> tuple[np.ndarray, float]:
        return self.rig.light_plane_cam()

    def _radiance(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(board radiance, laser radiance) of pose k, both (H, W) float32."""
        if k in self._cache:
            return self._cache[k]
        from core.camera import invert_T, make_T, rot_x
        from core.sim.board import target_albedo
        from core.sim.laser import render_laser_view
        from core.sim.render import intersect_plane, render_plane
        from core.sim.workpiece import HeightGrid

        cam, spec = self.camera, self.spec
        T = self.poses[k]
        alb_fn = target_albedo(spec)
        wall_level = 0.08
        # a second camera object keeps its own 2x ray-map cache (CameraModel caches one factor at a time)
        if not hasattr(self, "_cam_ss2"):
            self._cam_ss2 = type(cam)(cam.K.copy(), cam.dist.copy(), cam.size, cam.camera_id)
        board = render_plane(self._cam_ss2, T, alb_fn, supersample=2, background=wall_level,
                             illumination=self.board_light)
        # laser on the board: a flat height grid in a board frame whose +z faces the camera
        T_flip = T @ make_T(rot_x(np.pi), np.zeros(3))
        sx0, sy0, sx1, sy1 = spec.sheet_extent_mm()
        dx = 0.05
        xs = np.arange(sx0 - 1, sx1 + 1 + dx, dx)
        yfs = np.arange(-sy1 - 1, -sy0 + 1 + dx, dx)
        xx, yy = np.meshgrid(xs, yfs)
        alb = np.nan_to_num(alb_fn(xx.astype(np.float32), (-yy).astype(np.float32)), nan=0.0)
        grid = HeightGrid(np.zeros_like(xx, np.float32), float(xs[0]), float(yfs[0]), dx, alb.astype(np.float32))
        T_flip_sensor = invert_T(T_flip) @ self.rig.T_cam_sensor
        out = render_laser_view(cam, T_flip, grid, self.rig.laser_in(T_flip_sensor), ambient=0.0,
                                speckle_contrast=self.speckle_contrast, seed=self.seed + 17 * k)
        x, y, valid = intersect_plane(cam, T, 1)
        on_sheet = valid & np.isfinite(alb_fn(x, y))
        laser = np.where(on_sheet, out.laser_radiance, 0.0).astype(np.float32)
        if self.wall:
            # a matt wall 40 mm behind the board centre, facing the camera
            c = apply_T_single(T, spec.object_points().mean(axis=0))
            T_wall = make_T(rot_x(np.pi), c + np.array([0.0, 0.0, 40.0]))  # +z of the wall frame faces the camera
            wall_grid = HeightGrid(np.zeros((50, 50), np.float32), -2000.0, -2000.0, 80.0, None)
            T_wall_sensor = invert_T(T_wall) @ self.rig.T_cam_sensor
            ow = render_laser_view(cam, T_wall, wall_grid, self.rig.laser_in(T_wall_sensor), ambient=0.0,
                                   speckle_contrast=self.speckle_contrast, seed=self.seed + 17 * k + 1)
            laser = laser + np.where(on_sheet, 0.0, 0.5 * ow.laser_radiance).astype(np.float32)
        self._cache = {k: (board, laser)}
        return board, laser

    def render_pair(self, k: int) -> tuple[np.ndarray, np.ndarray, dict]:
        """(laser-off image, laser-on image, truth) of pose k."""
        board, laser = self._radiance(k)
        rng = np.random.default_rng((self.seed, k))
        from core.sim.sensor import expose

        off = expose(board, rng, read_noise_dn=self.read_noise_dn, blur_sigma_px=0.6)
        on = expose(board + laser, rng, read_noise_dn=self.read_noise_dn, blur_sigma_px=0.6)
        return off, on, self.truth(k)

    def truth(self, k: int) -> dict:
        n, d = self.light_plane
        return {"T_cam_board": self.poses[k].tolist(), "light_plane": {"normal": n.tolist(), "distance_mm": d},
                "target": self.spec.to_dict(), "camera": self.camera.to_dict()}

    def render(self, index: int):
        from core.frame import Frame
        from core.sim.sensor import expose

        index = int(index)
        k = (index // 2) % len(self.poses)
        laser_on = index % 2 == 1
        board, laser = self._radiance(k)
        rng = np.random.default_rng((self.seed, index))
        img = expose(board + laser if laser_on else board, rng, read_noise_dn=self.read_noise_dn, blur_sigma_px=0.6)
        return Frame(index, index / self.nominal_fps, img,
                     meta={"scene": self.name, "source": f"sim:{self.name}", "laser_on": laser_on, "pose_index": k,
                           "truth": self.truth(k)})


def apply_T_single(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return T[:3, :3] @ np.asarray(p, float) + T[:3, 3]


# =========================================================================== concave workpiece
#: the paper-000 standard concave workpiece: groove (arc) widths in mm
CONCAVE_WIDTHS_MM = (3.0, 5.0, 7.0, 9.0, 11.0, 13.0, 15.0)


@dataclass
class ConcaveWorkpiece:
    """Plate with circular-arc grooves along +y (the travel).

    Groove i has chord width ``widths_mm[i]`` at the top surface (z = 0), depth ``depth_ratio``
    x width, centre ``centres_mm[i]`` (x). The cross-section is exactly a circle of radius
    ``radius(i)``; lands of ``land_mm`` separate the grooves.
    """

    widths_mm: tuple[float, ...] = CONCAVE_WIDTHS_MM
    depth_ratio: float = 0.25
    land_mm: float = 6.0
    margin_mm: float = 12.0
    length_mm: float = 30.0
    dx_mm: float = 0.02
    centres_mm: tuple[float, ...] = field(default=())

    def __post_init__(self) -> None:
        if not self.centres_mm:
            total = sum(self.widths_mm) + self.land_mm * (len(self.widths_mm) - 1)
            x = -total / 2
            c = []
            for w in self.widths_mm:
                c.append(x + w / 2)
                x += w + self.land_mm
            self.centres_mm = tuple(c)

    def depth(self, i: int) -> float:
        return self.depth_ratio * self.widths_mm[i]

    def radius(self, i: int) -> float:
        w, h = self.widths_mm[i], self.depth(i)
        return (w * w / 4 + h * h) / (2 * h)

    def height(self, x: np.ndarray) -> np.ndarray:
        """Exact cross-section z(x) (mm)."""
        z = np.zeros_like(np.asarray(x, float))
        for i, (c, w) in enumerate(zip(self.centres_mm, self.widths_mm)):
            R, h = self.radius(i), self.depth(i)
            u = x - c
            inside = np.abs(u) < w / 2
            z = np.where(inside, (R - h) - np.sqrt(np.maximum(R * R - u * u, 0.0)), z)
        return z

    def grid(self):
        from core.sim.workpiece import HeightGrid

        half = (self.centres_mm[-1] + self.widths_mm[-1] / 2) + self.margin_mm
        x = np.arange(-half, half + self.dx_mm / 2, self.dx_mm)
        y = np.arange(-5.0, self.length_mm + self.dx_mm / 2, self.dx_mm)
        zrow = self.height(x).astype(np.float32)
        z = np.repeat(zrow[None, :], len(y), axis=0)
        return HeightGrid(z, float(x[0]), float(y[0]), self.dx_mm, None, None, "concave standard workpiece")


class ConcaveScene:
    """Scene "concave": the profile sensor passes over each groove of the standard concave
    workpiece in turn (``frames_per_groove`` frames per groove, 0.5 mm apart along y).

    ``Frame.meta``: ``encoder_mm`` (y of the pass), ``groove_index``, ``T_work_sensor``,
    ``truth`` = {``width_mm`` of the groove under the sensor, ``groove_centre_x_mm``,
    ``stripe_v_px`` per column}.
    """

    def __init__(self, rig=None, work: ConcaveWorkpiece | None = None, frames_per_groove: int = 12, seed: int = 0,
                 read_noise_dn: float = 2.0, speckle_contrast: float = 0.35, step_mm: float = 0.5,
                 name: str = "concave") -> None:
        from core.sim.profile_sensor import ProfileSensorRig

        self.rig = rig or ProfileSensorRig()
        self.camera = self.rig.camera
        self.work = work or ConcaveWorkpiece()
        self.grid = self.work.grid()
        self.frames_per_groove = frames_per_groove
        self.n_frames = frames_per_groove * len(self.work.widths_mm)
        self.seed = seed
        self.read_noise_dn = read_noise_dn
        self.speckle_contrast = speckle_contrast
        self.step_mm = step_mm
        self.name = name
        self.nominal_fps = 10.0

    def T_work_sensor(self, index: int) -> tuple[np.ndarray, int]:
        from core.camera import make_T

        g = (int(index) // self.frames_per_groove) % len(self.work.widths_mm)
        j = int(index) % self.frames_per_groove
        return make_T(np.eye(3), [self.work.centres_mm[g], 2.0 + j * self.step_mm, 0.0]), g

    def render(self, index: int):
        from core.camera import invert_T
        from core.frame import Frame
        from core.sim.laser import render_laser_view
        from core.sim.sensor import expose

        T_ws, g = self.T_work_sensor(index)
        T_cam_work = self.rig.T_cam_sensor @ invert_T(T_ws)
        out = render_laser_view(self.camera, T_cam_work, self.grid, self.rig.laser_in(T_ws),
                                speckle_contrast=self.speckle_contrast, seed=self.seed)
        rng = np.random.default_rng((self.seed, int(index)))
        img = expose(out.radiance, rng, read_noise_dn=self.read_noise_dn, blur_sigma_px=0.6)
        truth = {"width_mm": self.work.widths_mm[g], "groove_centre_x_mm": self.work.centres_mm[g],
                 "depth_mm": self.work.depth(g), "radius_mm": self.work.radius(g),
                 "stripe_v_px": out.stripe_v_px.tolist()}
        meta = {"scene": self.name, "source": f"sim:{self.name}", "encoder_mm": float(T_ws[1, 3]),
                "groove_index": g, "T_work_sensor": T_ws.tolist(), "truth": truth}
        return Frame(int(index), int(index) / self.nominal_fps, img, meta=meta)


def _register() -> None:
    from core.sim.scenes import register_scene

    @register_scene("light-plane", "Chessboard poses in front of the profile sensor, laser off/on pairs")
    def _light_plane(seed: int = 0, **options):
        """Chessboard poses in front of the profile sensor, laser off/on pairs."""
        return LightPlaneScene(seed=seed, **options)

    @register_scene("concave", "Profile sensor passes over the standard concave workpiece (grooves 3-15 mm)")
    def _concave(seed: int = 0, **options):
        """Profile sensor passes over the standard concave workpiece (grooves 3-15 mm)."""
        return ConcaveScene(seed=seed, **options)


_register()
