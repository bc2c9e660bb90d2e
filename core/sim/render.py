"""Inverse-mapping renderer of the simulated cell.

Every (sub-)pixel's ray, from the camera's cached ray map (lens distortion included), is
intersected with the scene: planes (targets) or height fields (workpieces). Shading functions
evaluate radiance at the hit points in the surface's own frame; the result is averaged down
to pixels (supersampling = area sampling of the pixel). Because the mapping is exact, the
ground truth of any scene point is simply ``camera.project(apply_T(T_cam_x, p))``.

Radiance is in relative units, 1.0 = the exposure that just saturates the sensor (see
``core.sim.sensor.expose``).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from core.camera import CameraModel, invert_T

AlbedoFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
HeightFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


def downsample(img: np.ndarray, s: int) -> np.ndarray:
    """Average s x s blocks: (H*s, W*s[, C]) -> (H, W[, C])."""
    if s == 1:
        return img
    h, w = img.shape[0] // s, img.shape[1] // s
    shape = (h, s, w, s) + img.shape[2:]
    return img.reshape(shape).mean(axis=(1, 3))


def intersect_plane(
    camera: CameraModel, T_cam_plane: np.ndarray, supersample: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Intersect every sub-pixel ray with the plane z = 0 of the frame ``plane``.

    Returns:
        (x_mm, y_mm, valid): hit coordinates in the plane frame, (H*s, W*s) float32 each,
        and a mask of rays that hit the plane in front of the camera.
    """
    d = camera.ray_map(supersample)  # camera frame, z = 1
    T_plane_cam = invert_T(T_cam_plane)
    R = T_plane_cam[:3, :3].astype(np.float32)
    o = T_plane_cam[:3, 3].astype(np.float32)  # camera centre in plane frame
    dz = d @ R[2]  # z component of ray directions in the plane frame
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -o[2] / dz
    valid = np.isfinite(t) & (t > 0)
    t = np.where(valid, t, 0).astype(np.float32)
    x = o[0] + t * (d @ R[0])
    y = o[1] + t * (d @ R[1])
    return x, y, valid


def render_plane(
    camera: CameraModel,
    T_cam_plane: np.ndarray,
    albedo: AlbedoFn,
    supersample: int = 2,
    background: float | np.ndarray | AlbedoFn = 0.05,
    illumination: float = 0.8,
) -> np.ndarray:
    """Radiance image (H, W) float32 of a planar target seen by ``camera``.

    Args:
        T_cam_plane: pose of the target frame in the camera frame (mm).
        albedo: f(x_mm, y_mm) -> reflectance in [0, 1] in the target frame; return NaN outside
            the target to show the background.
        supersample: sub-pixel samples per axis (area anti-aliasing).
        background: radiance where the ray misses the target (constant or image (H*s, W*s)).
        illumination: radiance of a white (albedo 1) target facing the camera.
    """
    x, y, valid = intersect_plane(camera, T_cam_plane, supersample)
    a = np.asarray(albedo(x, y), np.float32)
    n_cam = T_cam_plane[:3, 2]
    # Lambertian with the light at the camera: cosine between the ray and the plane normal.
    d = camera.ray_map(supersample)
    cosang = np.abs(d @ n_cam.astype(np.float32)) / np.linalg.norm(d, axis=2)
    rad = illumination * a * cosang
    bg = background(x, y) if callable(background) else background
    hit = valid & np.isfinite(rad)
    rad = np.where(hit, rad, bg).astype(np.float32)
    return downsample(rad, supersample)


def intersect_heightfield(
    camera: CameraModel,
    T_cam_world: np.ndarray,
    height: HeightFn,
    supersample: int = 1,
    z_guess: float = 0.0,
    iterations: int = 8,
) -> tuple[np.ndarray, np.ndarray]:
    """Intersect every sub-pixel ray with the surface z = height(x, y) of the world frame.

    Uses secant iteration on f(t) = z(t) - height(x(t), y(t)), started at the planes
    z = z_guess and z = z_guess + 1 mm. Valid for height fields without overhangs as seen from
    the camera (the workpieces of the cell: plates, beads, grooves).

    Returns:
        (points_world (H*s, W*s, 3) float32 mm, valid mask).
    """
    d_cam = camera.ray_map(supersample)
    T_world_cam = invert_T(T_cam_world)
    R = T_world_cam[:3, :3].astype(np.float32)
    o = T_world_cam[:3, 3].astype(np.float32)
    d = d_cam @ R.T  # world-frame directions (not unit)

    def f(t: np.ndarray) -> np.ndarray:
        p = o + t[..., None] * d
        return p[..., 2] - height(p[..., 0], p[..., 1])

    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (z_guess - o[2]) / d[..., 2]
        t1 = (z_guess + 1.0 - o[2]) / d[..., 2]
    t0 = np.nan_to_num(t0, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)
    t1 = np.nan_to_num(t1, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)
    f0, f1 = f(t0), f(t1)
    for _ in range(iterations):
        denom = f1 - f0
        safe = np.abs(denom) > 1e-9
        t2 = np.where(safe, t1 - f1 * (t1 - t0) / np.where(safe, denom, 1.0), t1)
        t0, f0 = t1, f1
        t1 = t2.astype(np.float32)
        f1 = f(t1)
    p = o + t1[..., None] * d
    valid = (t1 > 0) & (np.abs(f1) < 1e-3)
    return p.astype(np.float32), valid


def heightfield_normals(height: HeightFn, x: np.ndarray, y: np.ndarray, h: float = 0.01) -> np.ndarray:
    """Unit surface normals (..., 3) of z = height(x, y) by central differences (step h mm)."""
    dzdx = (height(x + h, y) - height(x - h, y)) / (2 * h)
    dzdy = (height(x, y + h) - height(x, y - h)) / (2 * h)
    n = np.stack([-dzdx, -dzdy, np.ones_like(dzdx)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)
