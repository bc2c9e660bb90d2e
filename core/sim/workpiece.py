"""Height-field workpieces of the simulated cell: plate, bead on plate, V-groove.

A workpiece is a ``HeightGrid``: heights z (mm) sampled on a regular grid in the workpiece
frame (x across the weld, y along the travel, z up; origin at the weld start on the plate
surface). Heights are looked up by bilinear interpolation with ``cv2.remap`` (fast in C for
millions of rays), so any surface - analytic, rough or measured - renders the same way.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np


_REMAP_WIDTH = 4096  # points per row of a cv2.remap lookup block


@dataclass
class HeightGrid:
    """Heights ``z[i, j]`` (mm) at ``x = x0 + j*dx``, ``y = y0 + i*dx``; reflectance ``albedo`` likewise.

    Attributes:
        z: float32 (ny, nx) heights in mm.
        x0, y0: coordinates of z[0, 0] in mm; dx: grid spacing in mm (both directions).
        albedo: optional float32 (ny, nx) diffuse reflectance in [0, 1] (None = uniform 0.6).
        shininess: optional float32 (ny, nx) specular weight in [0, 1] (None = 0): the bead's
            metallic lustre, which gives specular highlights and stripe loss.
    """

    z: np.ndarray
    x0: float
    y0: float
    dx: float
    albedo: np.ndarray | None = None
    shininess: np.ndarray | None = None
    description: str = ""
    _grad: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.z = np.ascontiguousarray(self.z, np.float32)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) in mm."""
        ny, nx = self.z.shape
        return (self.x0, self.x0 + (nx - 1) * self.dx, self.y0, self.y0 + (ny - 1) * self.dx)

    def _lookup(self, grid: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        # grid coordinates (x - x0) / dx in float32, computed in place (one temporary each)
        mx = np.subtract(np.asarray(x, np.float32), np.float32(self.x0), dtype=np.float32)
        mx /= np.float32(self.dx)
        my = np.subtract(np.asarray(y, np.float32), np.float32(self.y0), dtype=np.float32)
        my /= np.float32(self.dx)
        shape = mx.shape
        mx, my = mx.ravel(), my.ravel()
        out = np.empty(mx.size, np.float32)
        # cv2.remap is limited to 32767 columns and parallelises over rows: look the points up as
        # a (rows, 4096) block plus one short row (bilinear interpolation is per point, so the
        # layout does not change any value).
        c = _REMAP_WIDTH
        head = (mx.size // c) * c
        if head:
            cv2.remap(grid, mx[:head].reshape(-1, c), my[:head].reshape(-1, c), cv2.INTER_LINEAR,
                      dst=out[:head].reshape(-1, c), borderMode=cv2.BORDER_REPLICATE)
        if head < mx.size:
            out[head:] = cv2.remap(grid, mx[head:].reshape(1, -1), my[head:].reshape(1, -1), cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_REPLICATE).ravel()
        return out.reshape(shape)

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Surface height (mm) at workpiece coordinates x, y (mm), any array shape."""
        return self._lookup(self.z, x, y)

    def gradient(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(dz/dx, dz/dy) at x, y."""
        if self._grad is None:
            gy, gx = np.gradient(self.z.astype(np.float64), self.dx)
            self._grad = (gx.astype(np.float32), gy.astype(np.float32))
        return self._lookup(self._grad[0], x, y), self._lookup(self._grad[1], x, y)

    def normals(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Unit surface normals (..., 3) in the workpiece frame."""
        gx, gy = self.gradient(x, y)
        n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
        # |n| summed x^2 + y^2 + z^2 in np.linalg.norm's order, without its slow length-3 reduction
        norm = np.sqrt((n[..., 0] * n[..., 0] + n[..., 1] * n[..., 1]) + n[..., 2] * n[..., 2])
        return n / norm[..., None]

    def z_max(self) -> float:
        """Highest surface point (mm; NaN samples ignored), cached per ``z`` array (do not edit ``z``
        in place after rendering; assign a new array instead)."""
        cached = self.__dict__.get("_z_max")
        if cached is None or cached[0] is not self.z:
            cached = (self.z, float(np.nanmax(self.z)))
            self.__dict__["_z_max"] = cached
        return cached[1]

    def albedo_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Diffuse albedo at x, y (the first half of ``reflectance``, without the shininess lookup)."""
        return self._lookup(self.albedo, x, y) if self.albedo is not None else np.full(np.shape(x), 0.6, np.float32)

    def reflectance(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(albedo, shininess) at x, y."""
        a = self._lookup(self.albedo, x, y) if self.albedo is not None else np.full(np.shape(x), 0.6, np.float32)
        s = self._lookup(self.shininess, x, y) if self.shininess is not None else np.zeros(np.shape(x), np.float32)
        return a, s

    def true_height_analytic(self) -> None:  # documentation hook
        """Ground truth is the grid itself: bilinear interpolation of ``z`` is the surface."""


def _grid(width_mm: float, length_mm: float, dx: float, y_start: float = -30.0) -> tuple[np.ndarray, np.ndarray]:
    x = np.arange(-width_mm / 2, width_mm / 2 + dx / 2, dx)
    y = np.arange(y_start, length_mm + dx / 2, dx)
    return np.meshgrid(x, y)


def _smooth_noise(shape: tuple[int, int], corr_px: float, rng: np.random.Generator) -> np.ndarray:
    n = rng.standard_normal(shape).astype(np.float32)
    if corr_px > 0:
        n = cv2.GaussianBlur(n, (0, 0), corr_px)
    s = n.std()
    return n / s if s > 0 else n


def plate(width_mm: float = 60.0, length_mm: float = 300.0, dx: float = 0.05, seed: int = 0) -> HeightGrid:
    """A flat mill-finished plate (z = 0) with a faint grey texture."""
    rng = np.random.default_rng(seed)
    xx, yy = _grid(width_mm, length_mm, dx)
    albedo = np.clip(0.55 + 0.05 * _smooth_noise(xx.shape, 3.0, rng), 0.05, 1).astype(np.float32)
    return HeightGrid(np.zeros_like(xx, np.float32), float(xx[0, 0]), float(yy[0, 0]), dx, albedo, None, "plate")


def bead_on_plate(
    width_mm: float = 60.0,
    length_mm: float = 300.0,
    bead_width_mm: float = 9.0,
    bead_height_mm: float = 2.2,
    ripple_mm: float = 0.08,
    ripple_pitch_mm: float = 1.6,
    wander_mm: float = 0.4,
    roughness_mm: float = 0.01,
    dx: float = 0.05,
    seed: int = 0,
) -> HeightGrid:
    """A weld bead on a plate along +y: circular-segment cross-section, ripples, wander, roughness.

    The cross-section is a circular arc of chord ``bead_width_mm`` and height ``bead_height_mm``
    (the arc approximation of paper 001); the centre line wanders slowly by ``wander_mm``; solidification
    ripples (chevrons) of amplitude ``ripple_mm`` at ``ripple_pitch_mm``; fine random roughness.
    """
    rng = np.random.default_rng(seed)
    xx, yy = _grid(width_mm, length_mm, dx)
    xc = wander_mm * np.sin(2 * np.pi * yy / 120.0 + rng.uniform(0, 6.28))
    half = bead_width_mm / 2
    R = (half**2 + bead_height_mm**2) / (2 * bead_height_mm)
    u = xx - xc
    inside = np.abs(u) < half
    cap = np.where(inside, np.sqrt(np.maximum(R**2 - u**2, 0)) - (R - bead_height_mm), 0.0)
    chevron = ripple_mm * np.cos(2 * np.pi * (yy + 0.15 * u**2) / ripple_pitch_mm) * (1 - (u / half) ** 2)
    z = cap + np.where(inside, chevron, 0.0)
    z = z + roughness_mm * _smooth_noise(xx.shape, 1.0, rng)
    albedo = np.where(inside, 0.45, 0.6) + 0.04 * _smooth_noise(xx.shape, 2.0, rng)
    shine = np.where(inside, 0.6, 0.05).astype(np.float32)
    shine = cv2.GaussianBlur(shine, (0, 0), 2.0)
    return HeightGrid(z.astype(np.float32), float(xx[0, 0]), float(yy[0, 0]), dx,
                      np.clip(albedo, 0.05, 1).astype(np.float32), shine, "bead_on_plate")


def v_groove(
    width_mm: float = 60.0,
    length_mm: float = 300.0,
    top_width_mm: float = 12.0,
    depth_mm: float = 4.0,
    root_gap_mm: float = 1.0,
    dx: float = 0.05,
    seed: int = 0,
) -> HeightGrid:
    """A V-groove butt joint along +y (the seam before welding)."""
    rng = np.random.default_rng(seed)
    xx, yy = _grid(width_mm, length_mm, dx)
    ax = np.abs(xx)
    slope = depth_mm / max(top_width_mm / 2 - root_gap_mm / 2, 1e-6)
    z = -np.clip((top_width_mm / 2 - ax) * slope, 0, depth_mm)
    albedo = np.clip(0.55 + 0.05 * _smooth_noise(xx.shape, 3.0, rng), 0.05, 1)
    return HeightGrid(z.astype(np.float32), float(xx[0, 0]), float(yy[0, 0]), dx, albedo.astype(np.float32), None,
                      "v_groove")
