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

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable

import numpy as np

from core.camera import CameraModel, apply_T, invert_T
import cv2

from core.sim.render import _secant_heightfield_reference, secant_heightfield, world_ray_components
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


def _norm3(v: np.ndarray) -> np.ndarray:
    """|v| (N, 1) of vectors (N, 3): the sum x^2 + y^2 + z^2 in that order, as np.linalg.norm adds
    them, without numpy's slow length-3 axis reduction."""
    return np.sqrt((v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1]) + v[:, 2] * v[:, 2])[:, None]


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products (N,) of (N, 3) arrays, summed in the order np.sum(a * b, axis=-1) uses."""
    return (a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]) + a[:, 2] * b[:, 2]


def _shade_laser(laser: LaserSheet, work: HeightGrid, pb: np.ndarray, d: np.ndarray, albedo: np.ndarray,
                 shine: np.ndarray, cam_centre: np.ndarray, speckle_contrast: float, speckle_grain_mm: float,
                 specular_exponent: float, seed: int) -> np.ndarray:
    """Laser radiance at surface points pb (N, 3) at signed distances d (N,) from the sheet."""
    xb, yb = pb[:, 0], pb[:, 1]
    n = work.normals(xb, yb)
    to_laser = laser.origin_mm.astype(np.float32) - pb
    to_laser /= _norm3(to_laser)
    cos_i = np.clip(_dot3(n, to_laser), 0, 1)
    E = laser.power * np.exp(-(d * d) / np.float32(2 * laser.sigma_mm**2))
    to_cam = cam_centre - pb
    to_cam /= _norm3(to_cam)
    half = to_laser + to_cam
    half /= _norm3(half)
    spec = np.clip(_dot3(n, half), 0, 1) ** specular_exponent
    diffuse_w = 1.0 - 0.7 * shine  # shiny metal scatters less diffusely: specular loss
    lr = E * (albedo * diffuse_w * cos_i + 3.0 * shine * spec)
    if speckle_contrast > 0:
        sp = _hash_noise(xb, yb, speckle_grain_mm, seed)
        lr = lr * (1 + speckle_contrast * (2 * sp - 1) * 1.7)
    return lr.astype(np.float32)


def _shade_laser_reference(laser: LaserSheet, work: HeightGrid, pb: np.ndarray, d: np.ndarray, albedo: np.ndarray,
                 shine: np.ndarray, cam_centre: np.ndarray, speckle_contrast: float, speckle_grain_mm: float,
                 specular_exponent: float, seed: int) -> np.ndarray:
    """``_shade_laser`` as first written (numpy axis reductions), for ``_render_laser_view_reference``."""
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


def _coarse_rays(camera: CameraModel, step: int, comps: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """(dx, dy, dz, 1/dz) of the coarse grid's rays, gathered once per camera orientation."""
    cache = camera.__dict__.setdefault("_coarse_ray_cache", {})
    hit = cache.get(step)
    if hit is None or hit[0] is not comps[0]:
        cidx, _ = _coarse_index(camera, step)
        hit = (comps[0], tuple(c[cidx] for c in comps))
        cache[step] = hit
    return hit[1]


def _upsample_maps(camera: CameraModel, step: int) -> tuple[np.ndarray, np.ndarray]:
    """cv2.remap maps (float32, H x W) from full-resolution pixels to coarse-grid coordinates."""
    cache = camera.__dict__.setdefault("_upsample_map_cache", {})
    if step not in cache:
        w, h = camera.size
        mx = (np.arange(w, dtype=np.float32) / step)[None, :].repeat(h, 0)
        my = (np.arange(h, dtype=np.float32) / step)[:, None].repeat(w, 1)
        cache[step] = (mx, my)
    return cache[step]


def _minus_origin(x: np.ndarray, y: np.ndarray, z: np.ndarray, laser: LaserSheet) -> np.ndarray:
    """(N, 3) float32 points minus the sheet origin: the values of ``stack([x, y, z]) - origin``,
    written column by column (numpy's broadcast over a length-3 last axis is slow)."""
    o_l = laser.origin_mm.astype(np.float32)
    out = np.empty((x.size, 3), np.float32)
    for k, c in enumerate((x, y, z)):
        np.subtract(c, o_l[k], out=out[:, k])
    return out


def _near_pixels(near: np.ndarray, step: int, w: int, h: int) -> np.ndarray:
    """Flat full-resolution indices (sorted) of the pixels whose coarse cell is marked in ``near``.

    Same pixels as ``cv2.resize(near, (w, h), INTER_NEAREST)`` (pixel (r, c) takes coarse cell
    (r // step, c // step) when the size is a multiple of step), built only over the marked rows.
    """
    if step == 1:
        return np.flatnonzero(near.ravel())
    if w % step or h % step:
        return np.flatnonzero(cv2.resize(near, (w, h), interpolation=cv2.INTER_NEAREST).ravel())
    rows = np.flatnonzero(near.any(axis=1))
    if rows.size == 0:
        return np.zeros(0, np.int64)
    r0, r1 = int(rows[0]), int(rows[-1]) + 1
    band = near[r0:r1].repeat(step, axis=0).repeat(step, axis=1)
    return np.flatnonzero(band.ravel()) + r0 * step * w


_pool: tuple[int, ThreadPoolExecutor] | None = None  # (pid that made it, one-worker pool)
_pool_lock = threading.Lock()
_SPLIT_MIN_RAYS = 100_000


def worker_pool() -> ThreadPoolExecutor:
    """The simulator's one helper thread (half of the coarse ray cast; the cell's noise draws)."""
    global _pool
    with _pool_lock:
        if _pool is None or _pool[0] != os.getpid():  # a forked child needs its own thread
            _pool = (os.getpid(), ThreadPoolExecutor(max_workers=1, thread_name_prefix="sim-render"))
        return _pool[1]


def on_helper_thread() -> bool:
    """True inside the helper thread (work for it must then be done inline: it cannot wait for itself)."""
    return threading.current_thread().name.startswith("sim-render")


def _secant_split(o: np.ndarray, dx: np.ndarray, dy: np.ndarray, dz: np.ndarray, inv_dz: np.ndarray,
                  height, z_guess: float, iterations: int, tol_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``secant_heightfield`` on many rays, the first half in a worker thread and the second in this
    one (numpy and OpenCV release the GIL in their loops). Every ray is iterated on its own, so
    the result is the same, value for value, as one call on all rays."""
    n = dx.size
    if n < _SPLIT_MIN_RAYS or (os.cpu_count() or 1) < 2 or on_helper_thread():
        return secant_heightfield(o, dx, dy, dz, inv_dz, height, z_guess, iterations=iterations, tol_mm=tol_mm)
    m = n // 2
    first = worker_pool().submit(secant_heightfield, o, dx[:m], dy[:m], dz[:m], inv_dz[:m], height, z_guess,
                                 iterations=iterations, tol_mm=tol_mm)
    second = secant_heightfield(o, dx[m:], dy[m:], dz[m:], inv_dz[m:], height, z_guess, iterations=iterations,
                                tol_mm=tol_mm)
    head = first.result()
    return tuple(np.concatenate([a, b]) for a, b in zip(head, second))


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
    pixel to full precision (1e-4 mm), which is where accuracy matters. Per-camera constants
    (coarse rays, upsampling maps) are cached on the camera, and everything the laser touches
    (fine rays, laser radiance, ground truth) is computed only over the rows of that band; the
    result is the same, value for value, as ``_render_laser_view_reference``.

    Args:
        T_cam_work: pose of the workpiece frame in the camera frame (mm).
        ambient: ambient radiance on a white surface (room light).
        glare: (u_px, v_px, radius_px, level) of an arc-glare blob added to the image, or None.
        coarse_step: sampling step (px) of the ambient image (1 = every pixel).
    """
    return _render_laser_view(camera, T_cam_work, work, laser, ambient, speckle_contrast, speckle_grain_mm,
                              specular_exponent, glare, seed, coarse_step)


def _render_laser_view(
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
    after_coarse: Callable[[], None] | None = None,
) -> LaserRender:
    """``render_laser_view``; ``after_coarse()`` is called once the coarse (two-thread) ray cast is
    done, e.g. to hand the helper thread other work while this one renders the laser band."""
    w, h = camera.size
    comps = world_ray_components(camera, T_cam_work, 1)
    o, dx, dy, dz, inv_dz = comps
    z_top = work.z_max() + 0.5
    _, cshape = _coarse_index(camera, coarse_step)
    cdx, cdy, cdz, cinv = _coarse_rays(camera, coarse_step, comps[1:])
    tc, fc, badc = _secant_split(o, cdx, cdy, cdz, cinv, work.height, z_top, iterations=8, tol_mm=1e-3)
    if after_coarse is not None:
        after_coarse()
    xc, yc, zc = o[0] + tc * cdx, o[1] + tc * cdy, o[2] + tc * cdz  # coarse hits (workpiece frame)
    vc = (tc > 0) & (np.abs(fc) < 1e-2) & ~badc
    alb_c = work.albedo_at(xc, yc)
    amb_c = np.where(vc, ambient * alb_c, 0.0).astype(np.float32).reshape(cshape)
    if coarse_step > 1:
        mx, my = _upsample_maps(camera, coarse_step)
        rad = cv2.remap(amb_c, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    else:
        rad = amb_c.reshape(h, w).copy()
    laser_rad = np.zeros((h, w), np.float32)
    stripe_v = np.full(w, np.nan)
    stripe_p = np.full((w, 3), np.nan)
    if laser is not None:
        dc = np.where(vc, _minus_origin(xc, yc, zc, laser) @ laser.normal.astype(np.float32), np.inf).reshape(cshape)
        # pixels whose coarse neighbours are within reach of the sheet get full-precision rays
        near = (np.abs(dc) < np.float32(10 * laser.sigma_mm + 0.3)).astype(np.uint8)
        near = cv2.dilate(near, np.ones((3, 3), np.uint8))
        fidx = _near_pixels(near, coarse_step, w, h)
        if fidx.size:  # else the sheet is nowhere near the visible surface: no light, no truth
            _laser_band(laser, work, T_cam_work, o, dx, dy, dz, inv_dz, z_top, fidx, w, rad, laser_rad,
                        stripe_v, stripe_p, speckle_contrast, speckle_grain_mm, specular_exponent, seed)
    if glare is not None:
        gu, gv, gr, level = glare
        vv, uu = np.mgrid[0:h, 0:w].astype(np.float32)
        rad = rad + level * np.exp(-((uu - gu) ** 2 + (vv - gv) ** 2) / (2 * gr * gr))
    return LaserRender(rad.astype(np.float32, copy=False), stripe_v, stripe_p, laser_rad)


def _laser_band(laser: LaserSheet, work: HeightGrid, T_cam_work: np.ndarray, o: np.ndarray, dx: np.ndarray,
                dy: np.ndarray, dz: np.ndarray, inv_dz: np.ndarray, z_top: float, fidx: np.ndarray, w: int,
                rad: np.ndarray, laser_rad: np.ndarray, stripe_v: np.ndarray, stripe_p: np.ndarray,
                speckle_contrast: float, speckle_grain_mm: float, specular_exponent: float, seed: int) -> None:
    """Full-precision rays on the pixels ``fidx`` (sorted flat indices): laser radiance into
    ``laser_rad`` and ``rad`` and the per-column ground truth into ``stripe_v``/``stripe_p``, in place.

    Only the rows r0..r1 that hold ``fidx`` are touched (elsewhere the laser radiance is 0 and no
    signed distance is known, so no column can have its stripe crossing there).
    """
    gdx, gdy, gdz = dx[fidx], dy[fidx], dz[fidx]
    tf, ff, badf = secant_heightfield(o, gdx, gdy, gdz, inv_dz[fidx], work.height, z_top, iterations=12, tol_mm=1e-4)
    xf, yf, zf = o[0] + tf * gdx, o[1] + tf * gdy, o[2] + tf * gdz
    pf = np.stack([xf, yf, zf], axis=-1)
    vf = (tf > 0) & (np.abs(ff) < 1e-3) & ~badf
    df = _minus_origin(xf, yf, zf, laser) @ laser.normal.astype(np.float32)
    lit = vf & (np.abs(df) < np.float32(6 * laser.sigma_mm))
    r0, r1 = int(fidx[0]) // w, int(fidx[-1]) // w + 1
    base = r0 * w
    lband = laser_rad[r0:r1]  # view
    if lit.any():
        alb, shine = work.reflectance(pf[lit, 0], pf[lit, 1])
        cam_centre = invert_T(T_cam_work)[:3, 3].astype(np.float32)
        lr = _shade_laser(laser, work, pf[lit], df[lit], alb, shine, cam_centre, speckle_contrast,
                          speckle_grain_mm, specular_exponent, seed)
        lband.ravel()[fidx[lit] - base] = lr
    rad[r0:r1] += lband
    # ground truth: per column, the row where the signed distance crosses zero
    nb = r1 - r0
    sel = fidx[vf] - base
    d1 = np.full(nb * w, np.nan, np.float32)
    d1[sel] = df[vf]
    d1 = d1.reshape(nb, w)
    where = np.empty(nb * w, np.int64)  # band pixel -> its row in pf (valid where d1 is finite)
    where[sel] = np.flatnonzero(vf)
    a, b = d1[:-1], d1[1:]
    with np.errstate(invalid="ignore"):
        cross = (np.sign(a) != np.sign(b)) & np.isfinite(a) & np.isfinite(b) & (np.abs(a - b) < 5 * laser.sigma_mm + 1)
    rows = np.where(cross.any(axis=0), np.argmax(cross, axis=0), -1)
    cols = np.nonzero(rows >= 0)[0]
    r = rows[cols]
    da, db = a[r, cols].astype(float), b[r, cols].astype(float)
    frac = da / (da - db)
    stripe_v[cols] = (r + r0) + frac
    pa, pb = pf[where[r * w + cols]].astype(float), pf[where[(r + 1) * w + cols]].astype(float)
    stripe_p[cols] = pa + frac[:, None] * (pb - pa)
    dim = lband.max(axis=0) < 0.02  # light hidden or too dim to see: no truth
    stripe_v[dim] = np.nan
    stripe_p[dim] = np.nan


def _render_laser_view_reference(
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
    """The straightforward (slower) version of ``render_laser_view``, kept to test that the fast
    one gives the same radiance and ground truth; same arguments and result."""
    w, h = camera.size
    o, dx, dy, dz, inv_dz = world_ray_components(camera, T_cam_work, 1)
    z_top = float(np.nanmax(work.z)) + 0.5
    cidx, cshape = _coarse_index(camera, coarse_step)
    tc, fc, badc = _secant_heightfield_reference(o, dx[cidx], dy[cidx], dz[cidx], inv_dz[cidx], work.height, z_top,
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
        tf, ff, badf = _secant_heightfield_reference(o, dx[fidx], dy[fidx], dz[fidx], inv_dz[fidx], work.height, z_top,
                                          iterations=12, tol_mm=1e-4)
        pf = np.stack([o[0] + tf * dx[fidx], o[1] + tf * dy[fidx], o[2] + tf * dz[fidx]], axis=-1)
        vf = (tf > 0) & (np.abs(ff) < 1e-3) & ~badf
        df = (pf - o_l) @ n_l
        lit = vf & (np.abs(df) < np.float32(6 * laser.sigma_mm))
        if lit.any():
            alb, shine = work.reflectance(pf[lit, 0], pf[lit, 1])
            cam_centre = invert_T(T_cam_work)[:3, 3].astype(np.float32)
            lr = _shade_laser_reference(laser, work, pf[lit], df[lit], alb, shine, cam_centre, speckle_contrast,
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
