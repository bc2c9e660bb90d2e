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
from core.sim.render import downsample, intersect_heightfield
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
    supersample: int = 1,
    seed: int = 0,
) -> LaserRender:
    """Render the camera's view of ``work`` lit by ``laser`` (None = laser off) and ambient light.

    Args:
        T_cam_work: pose of the workpiece frame in the camera frame (mm).
        ambient: ambient radiance on a white surface (room light).
        glare: (u_px, v_px, radius_px, level) of an arc-glare blob added to the image, or None.
        supersample: sub-pixel samples per axis for the radiance (the truth uses pixel centres).
    """
    refine = None
    if laser is not None:
        n_l = laser.normal.astype(np.float32)
        o_l = laser.origin_mm.astype(np.float32)
        band_mm = np.float32(8 * laser.sigma_mm + 0.1)

        def refine(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
            return np.abs((x - o_l[0]) * n_l[0] + (y - o_l[1]) * n_l[1] + (z - o_l[2]) * n_l[2]) < band_mm

    pts, valid = intersect_heightfield(camera, T_cam_work, work.height, supersample,
                                       z_guess=float(np.nanmax(work.z)) + 0.5, iterations=10, refine_where=refine)
    x, y = pts[..., 0], pts[..., 1]
    albedo, shine = work.reflectance(x, y)
    rad = ambient * albedo
    laser_rad = np.zeros_like(rad)
    if laser is not None:
        d_all = laser.signed_distance(pts)
        # Shade only the band the sheet actually lights (|d| < 6 sigma): a few thousand pixels.
        band = valid & (np.abs(d_all) < np.float32(6 * laser.sigma_mm))
        pb = pts[band]
        xb, yb = pb[:, 0], pb[:, 1]
        n = work.normals(xb, yb)
        to_laser = laser.origin_mm.astype(np.float32) - pb
        to_laser /= np.linalg.norm(to_laser, axis=-1, keepdims=True)
        cos_i = np.clip(np.sum(n * to_laser, axis=-1), 0, 1)
        d = d_all[band]
        E = laser.power * np.exp(-(d * d) / np.float32(2 * laser.sigma_mm**2))
        cam_centre = invert_T(T_cam_work)[:3, 3].astype(np.float32)
        to_cam = cam_centre - pb
        to_cam /= np.linalg.norm(to_cam, axis=-1, keepdims=True)
        half = to_laser + to_cam
        half /= np.linalg.norm(half, axis=-1, keepdims=True)
        spec = np.clip(np.sum(n * half, axis=-1), 0, 1) ** specular_exponent
        ab, sb = albedo[band], shine[band]
        diffuse_w = 1.0 - 0.7 * sb  # shiny metal scatters less diffusely: specular loss
        lr = E * (ab * diffuse_w * cos_i + 3.0 * sb * spec)
        if speckle_contrast > 0:
            sp = _hash_noise(xb, yb, speckle_grain_mm, seed)
            lr = lr * (1 + speckle_contrast * (2 * sp - 1) * 1.7)
        laser_rad[band] = lr
        rad = rad + laser_rad
    rad = np.where(valid, rad, 0.0).astype(np.float32)
    rad = downsample(rad, supersample)
    laser_rad = downsample(np.where(valid, laser_rad, 0.0).astype(np.float32), supersample)
    if glare is not None:
        gu, gv, gr, level = glare
        vv, uu = np.mgrid[0:rad.shape[0], 0:rad.shape[1]].astype(np.float32)
        rad = rad + level * np.exp(-((uu - gu) ** 2 + (vv - gv) ** 2) / (2 * gr * gr))

    W = camera.width
    stripe_v = np.full(W, np.nan)
    stripe_p = np.full((W, 3), np.nan)
    if laser is not None:
        if supersample == 1:
            p1, v1 = pts, valid
        else:
            p1, v1 = intersect_heightfield(camera, T_cam_work, work.height, 1,
                                           z_guess=float(np.nanmax(work.z)) + 0.5, iterations=10,
                                           refine_where=refine)
        d1 = d_all if supersample == 1 else laser.signed_distance(p1)
        d1 = np.where(v1, d1, np.nan)
        a, b = d1[:-1], d1[1:]
        cross = (np.sign(a) != np.sign(b)) & np.isfinite(a) & np.isfinite(b) & (np.abs(a - b) < 5 * laser.sigma_mm + 1)
        # keep the crossing nearest the brightest laser row of each column (visible surface)
        rows = np.where(cross.any(axis=0), np.argmax(cross, axis=0), -1)
        cols = np.nonzero(rows >= 0)[0]
        r = rows[cols]
        da, db = a[r, cols], b[r, cols]
        frac = da / (da - db)
        stripe_v[cols] = r + frac
        pa, pb = p1[r, cols], p1[r + 1, cols]
        stripe_p[cols] = pa + frac[:, None] * (pb - pa)
        # a column whose laser light is hidden or too dim to see has no truth
        peak = laser_rad.max(axis=0)
        dim = peak < 0.02
        stripe_v[dim] = np.nan
        stripe_p[dim] = np.nan
    return LaserRender(rad, stripe_v, stripe_p, laser_rad)
