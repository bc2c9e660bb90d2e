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

import contextlib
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


def world_ray_components(camera: CameraModel, T_cam_world: np.ndarray, supersample: int = 1
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Camera centre and flat world-frame ray components (dx, dy, dz, 1/dz) of every sub-pixel.

    Directions have z = 1 in the camera frame (not unit). Cached per camera orientation: a scan
    moves the camera by translation only, so this is computed once per pass.
    """
    d_cam = camera.ray_map(supersample)
    T_world_cam = invert_T(T_cam_world)
    R = T_world_cam[:3, :3].astype(np.float32)
    o = T_world_cam[:3, 3].astype(np.float32)
    cache = camera.__dict__.setdefault("_world_dir_cache", {})
    key = (R.tobytes(), supersample)
    if key not in cache:
        cache.clear()
        comps = [np.ascontiguousarray((d_cam[..., 0] * R[k, 0] + d_cam[..., 1] * R[k, 1] + R[k, 2]).ravel())
                 for k in range(3)]
        with np.errstate(divide="ignore"):
            comps.append(np.float32(1.0) / comps[2])
        cache[key] = tuple(comps)
    dx, dy, dz, inv_dz = cache[key]
    return o, dx, dy, dz, inv_dz


_DENSE_FRACTION = 0.5  # active share of rays above which a secant step works on whole arrays
_no_errstate = contextlib.nullcontext()


def secant_heightfield(
    o: np.ndarray, dx: np.ndarray, dy: np.ndarray, dz: np.ndarray, inv_dz: np.ndarray,
    height: HeightFn, z_guess: float, iterations: int = 10, tol_mm: float = 1e-4,
    refine_where: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None,
    coarse_tol_mm: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray parameters t where rays o + t d meet z = height(x, y), for flat arrays of rays.

    Secant iteration on f(t) = z(t) - height(x(t), y(t)) from the planes z = z_guess and
    z = z_guess - 1 mm; rays drop out once |f| < tol_mm, or once |f| < coarse_tol_mm when
    ``refine_where(x, y, z)`` does not select them. Returns (t, f(t), bad) where bad marks rays
    parallel to the planes.
    """

    in_place = all(np.asarray(a).dtype == np.float32 for a in (o, dx, dy, dz, inv_dz))

    def f(t: np.ndarray, idx: np.ndarray | None) -> np.ndarray:
        # (o_z + t d_z) - height(o_x + t d_x, o_y + t d_y), in place for float32 rays (same values)
        ddx, ddy, ddz = (dx, dy, dz) if idx is None else (dx[idx], dy[idx], dz[idx])
        if not in_place:
            return (o[2] + t * ddz) - height(o[0] + t * ddx, o[1] + t * ddy)
        x = t * ddx
        x += o[0]
        y = t * ddy
        y += o[1]
        z = t * ddz
        z += o[2]
        hz = height(x, y)
        if isinstance(hz, np.ndarray) and hz.dtype == z.dtype and hz.shape == z.shape:
            z -= hz
            return z
        return z - hz  # a height function of another dtype: numpy's promotion, as before

    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (np.float32(z_guess) - o[2]) * inv_dz
        t1 = (np.float32(z_guess - 1.0) - o[2]) * inv_dz
    bad = ~(np.isfinite(t0) & np.isfinite(t1))
    if bad.any():
        t0[bad] = 0.0
        t1[bad] = 0.0
    f0, f1 = f(t0, None), f(t1, None)
    tol = np.float32(tol_mm)
    idx = None
    n = t0.size
    for _ in range(iterations):
        # While most rays are still active, iterate on the whole arrays and keep the converged
        # rays' values with masked copies (cheaper than gathering and scattering nearly all of
        # them); each active ray gets exactly the same arithmetic either way.
        dense = idx is not None and idx.size > _DENSE_FRACTION * n
        if idx is None or dense:
            ta, fa, tb, fb = t0, f0, t1, f1
        else:
            ta, fa, tb, fb = t0[idx], f0[idx], t1[idx], f1[idx]
        with np.errstate(invalid="ignore", over="ignore") if dense else _no_errstate:
            denom = fb - fa
            safe = np.abs(denom) > 1e-9
            step = np.divide(fb * (tb - ta), denom, out=np.zeros_like(tb), where=safe)
            tn = tb - step
            fn = f(tn, None if dense else idx)
        if idx is None:
            t0, f0, t1, f1 = t1, f1, tn, fn
            idx = np.flatnonzero(np.abs(fn) > tol)
        elif dense:
            active = np.zeros(n, bool)
            active[idx] = True
            np.copyto(t0, t1, where=active)
            np.copyto(f0, f1, where=active)
            np.copyto(t1, tn, where=active)
            np.copyto(f1, fn, where=active)
            with np.errstate(invalid="ignore"):
                idx = np.flatnonzero(active & (np.abs(fn) > tol))
        else:
            t0[idx], f0[idx], t1[idx], f1[idx] = tb, fb, tn, fn
            idx = idx[np.abs(fn) > tol]
        if idx.size and coarse_tol_mm > tol_mm:
            coarse_ok = np.abs(f1[idx]) < np.float32(coarse_tol_mm)
            if coarse_ok.any():
                if refine_where is None:
                    idx = idx[~coarse_ok]
                else:
                    ti = t1[idx]
                    keep = refine_where(o[0] + ti * dx[idx], o[1] + ti * dy[idx], o[2] + ti * dz[idx])
                    idx = idx[~coarse_ok | keep]
        if idx.size == 0:
            break
    return t1, f1, bad


def _secant_heightfield_reference(
    o: np.ndarray, dx: np.ndarray, dy: np.ndarray, dz: np.ndarray, inv_dz: np.ndarray,
    height: HeightFn, z_guess: float, iterations: int = 10, tol_mm: float = 1e-4,
    refine_where: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None,
    coarse_tol_mm: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``secant_heightfield`` as first written (gathers the active rays in every step); kept as the
    reference that the faster version is tested and benchmarked against. Same arguments and result."""

    def f(t: np.ndarray, idx: np.ndarray | None) -> np.ndarray:
        if idx is None:
            return (o[2] + t * dz) - height(o[0] + t * dx, o[1] + t * dy)
        return (o[2] + t * dz[idx]) - height(o[0] + t * dx[idx], o[1] + t * dy[idx])

    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (np.float32(z_guess) - o[2]) * inv_dz
        t1 = (np.float32(z_guess - 1.0) - o[2]) * inv_dz
    bad = ~np.isfinite(t0) | ~np.isfinite(t1)
    t0[bad] = 0.0
    t1[bad] = 0.0
    f0, f1 = f(t0, None), f(t1, None)
    tol = np.float32(tol_mm)
    idx = None
    for _ in range(iterations):
        if idx is None:
            ta, fa, tb, fb = t0, f0, t1, f1
        else:
            ta, fa, tb, fb = t0[idx], f0[idx], t1[idx], f1[idx]
        denom = fb - fa
        safe = np.abs(denom) > 1e-9
        step = np.divide(fb * (tb - ta), denom, out=np.zeros_like(tb), where=safe)
        tn = tb - step
        fn = f(tn, idx)
        if idx is None:
            t0, f0, t1, f1 = t1, f1, tn, fn
            idx = np.flatnonzero(np.abs(fn) > tol)
        else:
            t0[idx], f0[idx], t1[idx], f1[idx] = tb, fb, tn, fn
            idx = idx[np.abs(fn) > tol]
        if idx.size and coarse_tol_mm > tol_mm:
            coarse_ok = np.abs(f1[idx]) < np.float32(coarse_tol_mm)
            if coarse_ok.any():
                if refine_where is None:
                    idx = idx[~coarse_ok]
                else:
                    ti = t1[idx]
                    keep = refine_where(o[0] + ti * dx[idx], o[1] + ti * dy[idx], o[2] + ti * dz[idx])
                    idx = idx[~coarse_ok | keep]
        if idx.size == 0:
            break
    return t1, f1, bad


def intersect_heightfield(
    camera: CameraModel,
    T_cam_world: np.ndarray,
    height: HeightFn,
    supersample: int = 1,
    z_guess: float = 0.0,
    iterations: int = 8,
    refine_where: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None,
    coarse_tol_mm: float = 1e-4,
) -> tuple[np.ndarray, np.ndarray]:
    """Intersect every sub-pixel ray with the surface z = height(x, y) of the world frame.

    Valid for height fields without overhangs as seen from the camera (the workpieces of the
    cell: plates, beads, grooves). With ``refine_where(x, y, z) -> bool mask`` only the selected
    hits are iterated beyond ``coarse_tol_mm`` (e.g. the band a laser sheet lights).

    Returns:
        (points_world (H*s, W*s, 3) float32 mm, valid mask).
    """
    o, dx, dy, dz, inv_dz = world_ray_components(camera, T_cam_world, supersample)
    shape = camera.ray_map(supersample).shape[:2]
    t1, f1, bad = secant_heightfield(o, dx, dy, dz, inv_dz, height, z_guess, iterations, 1e-4,
                                     refine_where, max(coarse_tol_mm, 1e-4))
    p = np.stack([o[0] + t1 * dx, o[1] + t1 * dy, o[2] + t1 * dz], axis=-1).reshape(shape + (3,))
    ok_tol = np.float32(max(1e-3, 2 * coarse_tol_mm))
    valid = ((t1 > 0) & (np.abs(f1) < ok_tol) & ~bad).reshape(shape)
    return p.astype(np.float32, copy=False), valid


def heightfield_normals(height: HeightFn, x: np.ndarray, y: np.ndarray, h: float = 0.01) -> np.ndarray:
    """Unit surface normals (..., 3) of z = height(x, y) by central differences (step h mm)."""
    dzdx = (height(x + h, y) - height(x - h, y)) / (2 * h)
    dzdy = (height(x, y + h) - height(x, y - h)) / (2 * h)
    n = np.stack([-dzdx, -dzdy, np.ones_like(dzdx)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)
