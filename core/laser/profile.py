"""Profile reconstruction: stripe points -> undistorted rays -> intersection with the light plane.

Frames (mm):
- camera frame: as in ``core.camera``.
- sensor frame S (``sensor_frame``): origin where the optical axis meets the light plane; x
  along the laser line, in the direction of increasing image column (the camera's x axis
  projected into the plane); z in the plane, perpendicular to x, towards the camera's side
  (for a sensor above a part: "up"); y = z x x, the plane's normal (for a scan perpendicular to
  the line: the travel direction). Profile points have y = 0 up to rounding. This matches
  ``core.sim.profile_sensor`` (x across the weld, y along the travel, z up) when the camera
  looks at the sensor origin.

``measure_grooves`` finds circular-arc grooves (the paper-000 standard concave workpiece) in
a profile and measures their width: a line fitted to the top surface beside each groove, a
circle fitted to the groove's inner points (edges excluded, where the stripe rounds the
corner), and the chord where they intersect.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.camera import CameraModel, apply_T, invert_T, make_T
from core.laser.plane import LightPlane
from core.laser.stripe import StripePoints


def sensor_frame(plane: LightPlane) -> np.ndarray:
    """T_cam_sensor (4x4, mm) of the light plane's sensor frame (see the module docstring)."""
    n = plane.normal
    if abs(n[2]) < 1e-6:
        raise ValueError("the light plane contains the optical axis; the sensor frame is undefined")
    origin = np.array([0.0, 0.0, plane.distance_mm / n[2]])
    x = np.array([1.0, 0.0, 0.0]) - n[0] * n
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 1.0, 0.0]) - n[1] * n
    x /= np.linalg.norm(x)
    z = np.cross(n, x)
    if z @ (-origin) < 0:  # towards the camera's side
        z = -z
    y = np.cross(z, x)
    return make_T(np.column_stack([x, y, z]), origin)


@dataclass
class Profile:
    """One reconstructed laser profile.

    Attributes:
        points_cam: (N, 3) mm, camera frame.
        points_sensor: (N, 3) mm, sensor frame (y ~ 0).
        uv: (N, 2) the stripe points used (px).
        intensity, width_px, flags: per point, from the stripe detector.
        T_cam_sensor: the sensor frame used.
    """

    points_cam: np.ndarray
    points_sensor: np.ndarray
    uv: np.ndarray
    intensity: np.ndarray
    width_px: np.ndarray
    flags: np.ndarray
    T_cam_sensor: np.ndarray
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(len(self.points_cam))

    @property
    def x_mm(self) -> np.ndarray:
        return self.points_sensor[:, 0]

    @property
    def z_mm(self) -> np.ndarray:
        return self.points_sensor[:, 2]


def reconstruct_profile(
    camera: CameraModel,
    plane: LightPlane,
    stripe: StripePoints | np.ndarray,
    T_cam_sensor: np.ndarray | None = None,
    drop_flags: int = 0,
) -> Profile:
    """3-D profile from stripe points (a StripePoints or (N, 2) u, v px).

    Points whose flags intersect ``drop_flags`` are left out (e.g. FLAG_DOUBLED). Points whose
    ray does not meet the plane in front of the camera are dropped.
    """
    if isinstance(stripe, StripePoints):
        keep = (stripe.flags & drop_flags) == 0 if drop_flags else np.ones(len(stripe), bool)
        uv = stripe.uv[keep]
        inten, width, flags = stripe.intensity[keep], stripe.width_px[keep], stripe.flags[keep]
    else:
        uv = np.asarray(stripe, float).reshape(-1, 2)
        inten = np.full(len(uv), np.nan)
        width = np.full(len(uv), np.nan)
        flags = np.zeros(len(uv), np.int32)
    T = sensor_frame(plane) if T_cam_sensor is None else T_cam_sensor
    if len(uv) == 0:
        z = np.zeros((0, 3))
        return Profile(z, z.copy(), np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0, np.int32), T)
    pc = plane.intersect_rays(camera.rays(uv))
    ok = np.all(np.isfinite(pc), axis=1)
    pc = pc[ok]
    ps = apply_T(invert_T(T), pc)
    return Profile(pc, ps, uv[ok], inten[ok], width[ok], flags[ok], T)


# =========================================================================== grooves
@dataclass
class Groove:
    """A circular-arc groove measured in a profile (sensor frame x, z in mm)."""

    x_left_mm: float
    x_right_mm: float
    width_mm: float
    depth_mm: float
    radius_mm: float
    centre_x_mm: float
    n_points: int
    circle_rms_mm: float


def _fit_line(x: np.ndarray, z: np.ndarray) -> tuple[float, float]:
    A = np.column_stack([x, np.ones_like(x)])
    (a, b), *_ = np.linalg.lstsq(A, z, rcond=None)
    return float(a), float(b)


def _top_line(x: np.ndarray, z: np.ndarray, tol_mm: float = 0.05, n_trials: int = 400,
              seed: int = 0) -> tuple[float, float, np.ndarray]:
    """The top surface z = a x + b of a grooved plate: the line through the most points that has
    (almost) no points above it (the upper envelope; grooves may hold most of the points).
    RANSAC on point pairs, then a trimmed least-squares refit."""
    rng = np.random.default_rng(seed)
    n = len(x)
    i, j = rng.integers(0, n, (2, n_trials))
    ok = np.abs(x[j] - x[i]) > 0.2 * (x.max() - x.min())
    i, j = i[ok], j[ok]
    if i.size == 0:
        return _robust_line(x, z)
    a = (z[j] - z[i]) / (x[j] - x[i])
    b = z[i] - a * x[i]
    sub = rng.choice(n, size=min(n, 1500), replace=False)
    r = z[sub][None, :] - (a[:, None] * x[sub][None, :] + b[:, None])
    score = np.sum(np.abs(r) < tol_mm, axis=1) - 5 * np.sum(r > 3 * tol_mm, axis=1)
    k = int(np.argmax(score))
    keep = np.abs(z - (a[k] * x + b[k])) < 3 * tol_mm
    return _robust_line(x[keep], z[keep])[:2] + (_near(x, z, *_robust_line(x[keep], z[keep])[:2], 3 * tol_mm),)


def _near(x: np.ndarray, z: np.ndarray, a: float, b: float, tol: float) -> np.ndarray:
    return np.abs(z - (a * x + b)) < tol


def _robust_line(x: np.ndarray, z: np.ndarray, iters: int = 4) -> tuple[float, float, np.ndarray]:
    """Line z = a x + b fitted to the majority by iterative trimming."""
    keep = np.ones(len(x), bool)
    a, b = 0.0, float(np.median(z))
    for _ in range(iters):
        a, b = _fit_line(x[keep], z[keep])
        r = z - (a * x + b)
        s = 1.4826 * np.median(np.abs(r[keep])) + 1e-6
        keep = np.abs(r) < max(3 * s, 0.02)
    return a, b, keep


def fit_circle(x: np.ndarray, z: np.ndarray, iters: int = 10) -> tuple[float, float, float, float]:
    """Geometric least-squares circle (xc, zc, R, rms mm): algebraic (Kasa) start, Gauss-Newton."""
    A = np.column_stack([x, z, np.ones_like(x)])
    rhs = x * x + z * z
    (c0, c1, c2), *_ = np.linalg.lstsq(A, rhs, rcond=None)
    xc, zc = c0 / 2, c1 / 2
    R = np.sqrt(max(c2 + xc * xc + zc * zc, 1e-12))
    for _ in range(iters):
        dx, dz = x - xc, z - zc
        d = np.hypot(dx, dz)
        d = np.where(d > 1e-12, d, 1e-12)
        r = d - R
        J = np.column_stack([-dx / d, -dz / d, -np.ones_like(d)])
        step, *_ = np.linalg.lstsq(J, -r, rcond=None)
        xc, zc, R = xc + step[0], zc + step[1], R + step[2]
        if np.max(np.abs(step)) < 1e-10:
            break
    r = np.hypot(x - xc, z - zc) - R
    return float(xc), float(zc), float(abs(R)), float(np.sqrt(np.mean(r * r)))


def measure_grooves(
    x_mm: np.ndarray,
    z_mm: np.ndarray,
    min_depth_mm: float = 0.15,
    min_width_mm: float = 1.0,
    edge_exclusion_mm: float = 0.1,
    side_mm: float = 4.0,
) -> list[Groove]:
    """Circular-arc grooves (concave, below the top surface) in a profile (x, z sensor frame).

    The top surface is the robust majority line; points more than ``min_depth_mm`` below it
    form groove candidates (runs without gaps > 0.5 mm). Per groove: the top line is refitted
    on up to ``side_mm`` of surface on both sides, a circle on the groove points further than
    ``edge_exclusion_mm`` (in x) from where the run leaves the surface, and the width is the
    chord between the circle's intersections with the top line.
    """
    x = np.asarray(x_mm, float)
    z = np.asarray(z_mm, float)
    o = np.argsort(x)
    x, z = x[o], z[o]
    if len(x) < 20:
        return []
    a, b, top = _top_line(x, z)
    below = (a * x + b) - z > min_depth_mm
    grooves: list[Groove] = []
    # runs of "below" points
    idx = np.nonzero(below)[0]
    if idx.size == 0:
        return []
    breaks = np.nonzero((np.diff(idx) > 1) & (np.diff(x[idx]) > 0.5))[0]
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [idx.size - 1]])
    for s0, e0 in zip(starts, ends):
        i0, i1 = idx[s0], idx[e0]
        xl, xr = x[i0], x[i1]
        if xr - xl < min_width_mm:
            continue
        # local top line from the surface beside the groove
        side = top & (((x < xl - edge_exclusion_mm) & (x > xl - side_mm - edge_exclusion_mm))
                      | ((x > xr + edge_exclusion_mm) & (x < xr + side_mm + edge_exclusion_mm)))
        if side.sum() >= 10 and np.any(x[side] < xl) and np.any(x[side] > xr):
            la, lb, _k = _robust_line(x[side], z[side])
        else:
            la, lb = a, b
        inner = (x > xl + edge_exclusion_mm) & (x < xr - edge_exclusion_mm) & ((la * x + lb) - z > min_depth_mm)
        if inner.sum() < 10:
            continue
        xi, zi = x[inner], z[inner]
        for _ in range(3):  # trim gross outliers (a stray stripe point on a steep wall)
            xc, zc, R, rms = fit_circle(xi, zi)
            r = np.hypot(xi - xc, zi - zc) - R
            s_r = 1.4826 * np.median(np.abs(r)) + 1e-9
            keep = np.abs(r) < 3.5 * s_r
            if keep.all() or keep.sum() < 10:
                break
            xi, zi = xi[keep], zi[keep]
        # intersect the circle with z = la x + lb: (x - xc)^2 + (la x + lb - zc)^2 = R^2
        A2 = 1 + la * la
        B2 = 2 * (la * (lb - zc) - xc)
        C2 = xc * xc + (lb - zc) ** 2 - R * R
        disc = B2 * B2 - 4 * A2 * C2
        if disc <= 0:
            continue
        q = np.sqrt(disc)
        x1, x2 = (-B2 - q) / (2 * A2), (-B2 + q) / (2 * A2)
        width = float((x2 - x1) * np.sqrt(A2))  # chord length along the top line
        # depth: distance from the top line to the circle's lowest point (perpendicular)
        depth = float(R - (zc - (la * xc + lb)) / np.sqrt(A2)) if zc > la * xc + lb - R else float("nan")
        grooves.append(Groove(float(x1), float(x2), width, depth, R, xc, int(len(xi)), rms))
    return grooves


def nearest_groove(grooves: list[Groove], x_mm: float = 0.0) -> Groove | None:
    """The groove whose centre is nearest ``x_mm`` (None when there is none)."""
    if not grooves:
        return None
    return min(grooves, key=lambda g: abs(g.centre_x_mm - x_mm))
