"""Line-structured-light rendering: a laser sheet on a height-field workpiece.

Physics (relative radiance units; 1.0 saturates the sensor at gain 1):
- The sheet is a plane in the workpiece frame with a Gaussian irradiance profile across it,
  ``E(d) = power * exp(-d^2 / (2 sigma^2))``, d = distance of the surface point to the plane (mm).
- Diffuse reflection: ``albedo * E * cos(theta_i)`` (theta_i between the laser direction and the
  surface normal, paper 001's L = k cos(theta) phi(z)); specular lobe (Blinn-Phong) weighted by
  the surface shininess, which saturates highlights on a shiny bead and throws light away from
  the camera elsewhere (specular loss).
- Speckle: multiplicative, spatially fixed on the surface (moves with the part), grain about
  ``speckle_grain_mm``, contrast ``speckle_contrast`` before pixel averaging.
- Ambient light on the part (room light, arc glare): ``ambient * albedo`` plus an optional glare blob.

Ground truth: for every image column, the sub-pixel row where the sheet's centre plane meets the
visible surface (linear interpolation of the signed distance between pixel centres), and the
3-D point there (workpiece frame, mm).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.camera import CameraModel, apply_T, invert_T
import cv2

from core.sim.render import secant_heightfield, world_ray_components
from core.sim.workpiece import HeightGrid


@dataclass
class LaserSheet:
    """A laser light sheet in the workpiece frame.

    Attributes:
        origin_mm: a point of the emitter (the fan apex), workpiece frame.
        normal: unit normal of the sheet's centre plane.
        sigma_mm: Gaussian sigma of the sheet thickness at the work distance (mm).
        power: peak irradiance (relative radiance of a white diffuse surface facing the laser).
    """

    origin_mm: np.ndarray
    normal: np.ndarray
    sigma_mm: float = 0.07
    power: float = 1.2

    def __post_init__(self) -> None:
        self.origin_mm = np.asarray(self.origin_mm, float)
        n = np.asarray(self.normal, float)
        self.normal = n / np.linalg.norm(n)

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        return (p - self.origin_mm.astype(np.float32)) @ self.normal.astype(np.float32)


def _hash_noise(x: np.ndarray, y: np.ndarray, grain: float, seed: int) -> np.ndarray:
    """Value noise in [0, 1) fixed to surface coordinates (mm), bilinear between lattice points."""
    gx, gy = x / grain, y / grain
    ix, iy = np.floor(gx), np.floor(gy)
    fx, fy = (gx - ix).astype(np.float32), (gy - iy).astype(np.float32)
    ix = ix.astype(np.int64)
    iy = iy.astype(np.int64)

    def h(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        v = (a * 73856093) ^ (b * 19349663) ^ (seed * 83492791)
        v = (v ^ (v >> 13)) * 1274126177
        return ((v ^ (v >> 16)) & 0xFFFF).astype(np.float32) / 65536.0

    a = h(ix, iy) * (1 - fx) + h(ix + 1, iy) * fx
    b = h(ix, iy + 1) * (1 - fx) + h(ix + 1, iy + 1) * fx
    return a * (1 - fy) + b * fy


@dataclass
class LaserRender:
    radiance: np.ndarray          #: (H, W) float32 relative radiance
    stripe_v_px: np.ndarray       #: (W,) true stripe row per column, NaN where not visible
    stripe_points_mm: np.ndarray  #: (W, 3) true 3-D points of the stripe centre, workpiece frame (NaN if none)
    laser_radiance: np.ndarray    #: (H, W) the laser's own contribution (before ambient)


def _shade_laser(laser: LaserSheet, work: HeightGrid, pb: np.ndarray, d: np.ndarray, albedo: np.ndarray,
                 shine: np.ndarray, cam_centre: np.ndarray, speckle_contrast: float, speckle_grain_mm: float,
                 specular_exponent: float, seed: int) -> np.ndarray:
    """Laser radiance at surface points pb (N, 3) at signed distances d (N,) from the sheet."""
    xb, yb = pb[:, 0], pb[:, 1]
    n = work.normals(xb, yb)
    to_laser = laser.origin_mm.astype(np.float32) - pb
    to_laser /= np.linalg.norm(to_laser, axis=-1, keepdims=True)
    cos_i = np.clip(np.sum(n * to_laser, axis=-1), 0, 1)
    E = laser.power * np.exp(-(d * d) / np.float32(2 * laser.sigma_mm**2))
    to_cam = cam_centre - pb
    to_cam /= np.linalg.norm(to_cam, axis=-1, keepdims=True)
    half = to_laser + to_cam
    half /= np.linalg.norm(half, axis=-1, keepdims=True)
    spec = np.clip(np.sum(n * half, axis=-1), 0, 1) ** specular_exponent
    diffuse_w = 1.0 - 0.7 * shine  # shiny metal scatters less diffusely: specular loss
    lr = E * (albedo * diffuse_w * cos_i + 3.0 * shine * spec)
    if speckle_contrast > 0:
        sp = _hash_noise(xb, yb, speckle_grain_mm, seed)
        lr = lr * (1 + speckle_contrast * (2 * sp - 1) * 1.7)
    return lr.astype(np.float32)


def _coarse_index(camera: CameraModel, step: int) -> tuple[np.ndarray, tuple[int, int]]:
    cache = camera.__dict__.setdefault("_coarse_idx_cache", {})
    if step not in cache:
        w, h = camera.size
        rows = np.arange(0, h, step)
        cols = np.arange(0, w, step)
        cache[step] = ((rows[:, None] * w + cols[None, :]).ravel(), (len(rows), len(cols)))
    return cache[step]


def render_laser_view(
    camera: CameraModel,
    T_cam_work: np.ndarray,
    work: HeightGrid,
    laser: LaserSheet | None,
    ambient: float = 0.12,
    speckle_contrast: float = 0.35,
    speckle_grain_mm: float = 0.02,
    specular_exponent: float = 40.0,
    glare: tuple[float, float, float, float] | None = None,
    seed: int = 0,
    coarse_step: int = 2,
) -> LaserRender:
    """Render the camera's view of ``work`` lit by ``laser`` (None = laser off) and ambient light.

    Two levels, for interactive rates at 1280x1024: the dim ambient image is ray-cast on every
    ``coarse_step``-th pixel and interpolated; the band the sheet lights is ray-cast at every
    pixel to full precision (1e-4 mm), which is where accuracy matters.

    Args:
        T_cam_work: pose of the workpiece frame in the camera frame (mm).
        ambient: ambient radiance on a white surface (room light).
        glare: (u_px, v_px, radius_px, level) of an arc-glare blob added to the image, or None.
        coarse_step: sampling step (px) of the ambient image (1 = every pixel).
    """
    w, h = camera.size
    o, dx, dy, dz, inv_dz = world_ray_components(camera, T_cam_work, 1)
    z_top = float(np.nanmax(work.z)) + 0.5
    cidx, cshape = _coarse_index(camera, coarse_step)
    tc, fc, badc = secant_heightfield(o, dx[cidx], dy[cidx], dz[cidx], inv_dz[cidx], work.height, z_top,
                                      iterations=8, tol_mm=1e-3)
    pc = np.stack([o[0] + tc * dx[cidx], o[1] + tc * dy[cidx], o[2] + tc * dz[cidx]], axis=-1)
    vc = (tc > 0) & (np.abs(fc) < 1e-2) & ~badc
    alb_c, _ = work.reflectance(pc[:, 0], pc[:, 1])
    amb_c = np.where(vc, ambient * alb_c, 0.0).astype(np.float32).reshape(cshape)
    if coarse_step > 1:
        mx = (np.arange(w, dtype=np.float32) / coarse_step)[None, :].repeat(h, 0)
        my = (np.arange(h, dtype=np.float32) / coarse_step)[:, None].repeat(w, 1)
        rad = cv2.remap(amb_c, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    else:
        rad = amb_c.reshape(h, w).copy()
    laser_rad = np.zeros((h, w), np.float32)
    stripe_v = np.full(w, np.nan)
    stripe_p = np.full((w, 3), np.nan)
    if laser is not None:
        n_l = laser.normal.astype(np.float32)
        o_l = laser.origin_mm.astype(np.float32)
        dc = np.where(vc, (pc - o_l) @ n_l, np.inf).reshape(cshape)
        # pixels whose coarse neighbours are within reach of the sheet get full-precision rays
        near = (np.abs(dc) < np.float32(10 * laser.sigma_mm + 0.3)).astype(np.uint8)
        near = cv2.dilate(near, np.ones((3, 3), np.uint8))
        near_full = cv2.resize(near, (w, h), interpolation=cv2.INTER_NEAREST) if coarse_step > 1 else near
        fidx = np.flatnonzero(near_full.ravel())
        tf, ff, badf = secant_heightfield(o, dx[fidx], dy[fidx], dz[fidx], inv_dz[fidx], work.height, z_top,
                                          iterations=12, tol_mm=1e-4)
        pf = np.stack([o[0] + tf * dx[fidx], o[1] + tf * dy[fidx], o[2] + tf * dz[fidx]], axis=-1)
        vf = (tf > 0) & (np.abs(ff) < 1e-3) & ~badf
        df = (pf - o_l) @ n_l
        lit = vf & (np.abs(df) < np.float32(6 * laser.sigma_mm))
        if lit.any():
            alb, shine = work.reflectance(pf[lit, 0], pf[lit, 1])
            cam_centre = invert_T(T_cam_work)[:3, 3].astype(np.float32)
            lr = _shade_laser(laser, work, pf[lit], df[lit], alb, shine, cam_centre, speckle_contrast,
                              speckle_grain_mm, specular_exponent, seed)
            laser_rad.ravel()[fidx[lit]] = lr
        rad = rad + laser_rad
        # ground truth: per column, the row where the signed distance crosses zero
        d1 = np.full(h * w, np.nan, np.float32)
        d1[fidx[vf]] = df[vf]
        d1 = d1.reshape(h, w)
        P = np.full((h * w, 3), np.nan, np.float32)
        P[fidx[vf]] = pf[vf]
        P = P.reshape(h, w, 3)
        a, b = d1[:-1], d1[1:]
        with np.errstate(invalid="ignore"):
            cross = (np.sign(a) != np.sign(b)) & np.isfinite(a) & np.isfinite(b) & (np.abs(a - b) < 5 * laser.sigma_mm + 1)
        rows = np.where(cross.any(axis=0), np.argmax(cross, axis=0), -1)
        cols = np.nonzero(rows >= 0)[0]
        r = rows[cols]
        da, db = a[r, cols].astype(float), b[r, cols].astype(float)
        frac = da / (da - db)
        stripe_v[cols] = r + frac
        pa, pb = P[r, cols].astype(float), P[r + 1, cols].astype(float)
        stripe_p[cols] = pa + frac[:, None] * (pb - pa)
        dim = laser_rad.max(axis=0) < 0.02  # light hidden or too dim to see: no truth
        stripe_v[dim] = np.nan
        stripe_p[dim] = np.nan
    if glare is not None:
        gu, gv, gr, level = glare
        vv, uu = np.mgrid[0:h, 0:w].astype(np.float32)
        rad = rad + level * np.exp(-((uu - gu) ** 2 + (vv - gv) ** 2) / (2 * gr * gr))
    return LaserRender(rad.astype(np.float32), stripe_v, stripe_p, laser_rad)
