"""Pool surface from the triangulated points (paper 002 section 7.1).

* **LOWESS** (locally weighted regression, Cleveland 1979) in two dimensions: at every query
  (x, y) the heights of the neighbouring points are fitted by a plane z = a + b dx + c dy with
  tricube weights w = (1 - (d / h)^3)^3 and the estimate is a. The paper's window is 6 px; it is
  converted to mm with the image scale at the pool (``mm_per_px``), and, because a window must
  hold enough points to fit a plane, the bandwidth is h = max(window, distance to the
  ``min_points``-th neighbour) (LOWESS's usual nearest-neighbour span as a floor). Two robust
  iterations re-weight the points by the bisquare of their residuals (6 x the median absolute
  residual), which removes the remaining mismatches and spatter droplets that sit above the
  surface. Where the nearest point is farther than ``max_gap_mm`` nothing is estimated (NaN): no
  surface is invented over gaps.
* **Pool centre**: the point of the cloud with the smallest smoothed z, (x0, y0, z0).
* **Symmetric completion**: the grid is laid out symmetrically about y = y0 and every node with
  no estimate takes the value of its mirror node (x, 2 y0 - y) when that one has one; those nodes
  are flagged ``completed``.
* **Measures**: depth = plate level - z0 (the plate level is the world z = 0 of the preset
  calibration by default: the technician sets the red origin dot at the plate surface, as in the
  paper, whose tracer heights are absolute z); width = 2 max |y - y0| and length = x extent of
  the robust pool points (those inside the pool region of the image).
* **Mesh**: two triangles per grid cell whose four corners have heights.

Frame: the preset world frame (x along the weld, y across, z up), mm.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree


@dataclass
class SurfaceConfig:
    window_px: float = 6.0          #: LOWESS window (paper: 6 px), converted with mm_per_px
    min_points: int = 10            #: the bandwidth covers at least this many points
    robust_iterations: int = 2
    grid_mm: float = 0.1            #: node spacing of the surface grid
    max_gap_mm: float = 0.8         #: no estimate farther than this from every point
    plate_z_mm: float = 0.0         #: world z of the plate surface (depth reference)
    symmetric_completion: bool = True
    max_grid_nodes: int = 400_000


@dataclass
class PoolSurface:
    """The reconstructed pool surface on a regular grid (world mm).

    Attributes:
        x_mm, y_mm: grid axes (nx,), (ny,); y is symmetric about ``symmetry_y_mm``.
        z_mm: (ny, nx) heights, NaN where nothing was reconstructed.
        measured: (ny, nx) nodes estimated from points; completed: filled from the mirror node.
        points_mm: (N, 3) input points; smoothed_z_mm (N,) LOWESS height at each point;
        weight: (N,) final robustness weight (0 = rejected as an outlier).
        centre_mm: (3,) the lowest smoothed point (x0, y0, z0).
        depth_mm, width_mm, length_mm: measures (see the module docstring).
    """

    x_mm: np.ndarray
    y_mm: np.ndarray
    z_mm: np.ndarray
    measured: np.ndarray
    completed: np.ndarray
    points_mm: np.ndarray
    smoothed_z_mm: np.ndarray
    weight: np.ndarray
    centre_mm: np.ndarray
    symmetry_y_mm: float
    plate_z_mm: float
    depth_mm: float
    width_mm: float
    length_mm: float
    bandwidth_mm: float
    stats: dict = field(default_factory=dict)

    def at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear height of the (completed) grid at world (x, y) mm; NaN outside."""
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        if len(self.x_mm) < 2 or len(self.y_mm) < 2:
            return np.full(np.broadcast(x, y).shape, np.nan)
        fx = (x - self.x_mm[0]) / (self.x_mm[1] - self.x_mm[0])
        fy = (y - self.y_mm[0]) / (self.y_mm[1] - self.y_mm[0])
        i0 = np.floor(fy).astype(int)
        j0 = np.floor(fx).astype(int)
        ny, nx = self.z_mm.shape
        ok = (i0 >= 0) & (j0 >= 0) & (i0 < ny - 1) & (j0 < nx - 1)
        i0c, j0c = np.clip(i0, 0, ny - 2), np.clip(j0, 0, nx - 2)
        ty, tx = fy - i0c, fx - j0c
        Z = self.z_mm
        z = ((1 - ty) * ((1 - tx) * Z[i0c, j0c] + tx * Z[i0c, j0c + 1])
             + ty * ((1 - tx) * Z[i0c + 1, j0c] + tx * Z[i0c + 1, j0c + 1]))
        return np.where(ok, z, np.nan)

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """(vertices (V, 3) mm, faces (F, 3) int): two triangles per fully valid grid cell."""
        ny, nx = self.z_mm.shape
        ok = np.isfinite(self.z_mm)
        idx = -np.ones((ny, nx), int)
        idx[ok] = np.arange(int(ok.sum()))
        X, Y = np.meshgrid(self.x_mm, self.y_mm)
        verts = np.column_stack([X[ok], Y[ok], self.z_mm[ok]])
        if ny < 2 or nx < 2:
            return verts, np.zeros((0, 3), int)
        a, b = idx[:-1, :-1], idx[:-1, 1:]
        c, d = idx[1:, :-1], idx[1:, 1:]
        cell = (a >= 0) & (b >= 0) & (c >= 0) & (d >= 0)
        f1 = np.column_stack([a[cell], b[cell], d[cell]])
        f2 = np.column_stack([a[cell], d[cell], c[cell]])
        return verts, np.concatenate([f1, f2]).astype(int)

    @property
    def valid_fraction(self) -> float:
        return float(np.isfinite(self.z_mm).mean()) if self.z_mm.size else 0.0


def lowess_2d(
    pts_xy: np.ndarray,
    z: np.ndarray,
    query_xy: np.ndarray,
    window_mm: float,
    min_points: int = 10,
    weights: np.ndarray | None = None,
    max_gap_mm: float = np.inf,
    tree: cKDTree | None = None,
) -> np.ndarray:
    """Local linear regression of z(x, y) at the query points (Q, 2) -> (Q,) (NaN: no support).

    Tricube kernel of bandwidth h = max(window_mm, distance to the min_points-th neighbour);
    ``weights`` (N,) multiply the kernel (robustness weights).
    """
    P = np.asarray(pts_xy, float)
    Q = np.asarray(query_xy, float).reshape(-1, 2)
    z = np.asarray(z, float)
    n = len(P)
    out = np.full(len(Q), np.nan)
    if n < 3 or len(Q) == 0:
        return out
    w_pt = np.ones(n) if weights is None else np.asarray(weights, float)
    tree = tree or cKDTree(P)
    k = int(min(n, max(min_points, 3) * 3))
    dist, idx = tree.query(Q, k=k)
    dist = dist.reshape(len(Q), -1)
    idx = idx.reshape(len(Q), -1)
    kk = min(max(min_points, 3), dist.shape[1]) - 1
    h = np.maximum(window_mm, dist[:, kk]) * 1.0001
    u = np.clip(dist / h[:, None], 0, 1)
    w = (1 - u**3) ** 3 * w_pt[idx]
    dx = P[idx, 0] - Q[:, :1]
    dy = P[idx, 1] - Q[:, 1:2]
    zz = z[idx]
    # weighted normal equations of z = a + b dx + c dy
    S0, Sx, Sy = w.sum(1), (w * dx).sum(1), (w * dy).sum(1)
    Sxx, Syy, Sxy = (w * dx * dx).sum(1), (w * dy * dy).sum(1), (w * dx * dy).sum(1)
    Sz, Sxz, Syz = (w * zz).sum(1), (w * dx * zz).sum(1), (w * dy * zz).sum(1)
    A = np.stack([np.stack([S0, Sx, Sy], -1), np.stack([Sx, Sxx, Sxy], -1), np.stack([Sy, Sxy, Syy], -1)], -2)
    bvec = np.stack([Sz, Sxz, Syz], -1)
    det = np.linalg.det(A)
    good = (np.abs(det) > 1e-12 * np.maximum(S0, 1e-12) ** 3) & (S0 > 1e-9) & (dist[:, 0] <= max_gap_mm)
    if good.any():
        sol = np.linalg.solve(A[good], bvec[good][..., None])[..., 0]
        out[good] = sol[:, 0]
    # where the plane is ill-conditioned (collinear neighbours) fall back to the weighted mean
    mean_ok = ~good & (S0 > 1e-9) & (dist[:, 0] <= max_gap_mm)
    out[mean_ok] = Sz[mean_ok] / S0[mean_ok]
    return out


def reconstruct_surface(
    points_mm: np.ndarray,
    mm_per_px: float,
    config: SurfaceConfig | None = None,
    pool_mask: np.ndarray | None = None,
) -> PoolSurface:
    """LOWESS surface, pool centre, symmetric completion and measures from (N, 3) points (mm).

    Args:
        points_mm: triangulated points (world mm), N >= 3.
        mm_per_px: image scale at the pool (mm per px of the left image) for the 6 px window.
        pool_mask: (N,) bool, points inside the pool region of the image (for width/length);
            default all.
    """
    cfg = config or SurfaceConfig()
    P = np.asarray(points_mm, float).reshape(-1, 3)
    finite = np.all(np.isfinite(P), 1)
    pool_mask = np.ones(len(P), bool) if pool_mask is None else np.asarray(pool_mask, bool)
    P, pool_mask = P[finite], pool_mask[finite]
    n = len(P)
    if n < 3:
        raise ValueError(f"a surface needs at least 3 points, got {n}")
    window = cfg.window_px * mm_per_px
    xy, z = P[:, :2], P[:, 2]
    tree = cKDTree(xy)
    wts = np.ones(n)
    zs = z.copy()
    for it in range(cfg.robust_iterations + 1):
        # leave-in LOWESS at the points themselves (residuals for the robustness weights)
        zs = lowess_2d(xy, z, xy, window, cfg.min_points, wts, tree=tree)
        if it == cfg.robust_iterations:
            break
        r = z - zs
        s = np.nanmedian(np.abs(r[wts > 0])) if np.any(wts > 0) else 0.0
        s = max(float(s), 1e-4)
        u = np.clip(r / (6.0 * s), -1, 1)
        wts = np.where(np.isfinite(u), (1 - u**2) ** 2, 0.0)
    good = (wts > 0.05) & np.isfinite(zs)
    # pool centre: the lowest smoothed point
    cand = np.flatnonzero(good & pool_mask) if np.any(good & pool_mask) else np.flatnonzero(good)
    i0 = cand[np.argmin(zs[cand])]
    centre = np.array([xy[i0, 0], xy[i0, 1], zs[i0]])
    y0 = float(centre[1])
    # grid symmetric about y0
    g = cfg.grid_mm
    xs_pts, ys_pts = xy[good, 0], xy[good, 1]
    x_lo, x_hi = float(xs_pts.min()), float(xs_pts.max())
    half = float(np.max(np.abs(ys_pts - y0))) if cfg.symmetric_completion else 0.0
    y_lo, y_hi = (y0 - half, y0 + half) if cfg.symmetric_completion else (float(ys_pts.min()), float(ys_pts.max()))
    nx = int(np.floor((x_hi - x_lo) / g)) + 1
    ky = int(np.ceil((y_hi - y0) / g)) if cfg.symmetric_completion else 0
    if cfg.symmetric_completion:
        y_axis = y0 + g * np.arange(-ky, ky + 1)
    else:
        y_axis = y_lo + g * np.arange(int(np.floor((y_hi - y_lo) / g)) + 1)
    x_axis = x_lo + g * np.arange(nx)
    if nx * len(y_axis) > cfg.max_grid_nodes:
        s = np.sqrt(nx * len(y_axis) / cfg.max_grid_nodes)
        return reconstruct_surface(points_mm, mm_per_px, SurfaceConfig(**{**cfg.__dict__, "grid_mm": g * s}), pool_mask)
    X, Y = np.meshgrid(x_axis, y_axis)
    q = np.column_stack([X.ravel(), Y.ravel()])
    gtree = cKDTree(xy[good])
    zq = lowess_2d(xy[good], z[good], q, window, cfg.min_points, wts[good], cfg.max_gap_mm, tree=gtree)
    Z = zq.reshape(X.shape)
    measured = np.isfinite(Z)
    completed = np.zeros_like(measured)
    if cfg.symmetric_completion:
        mirror = Z[::-1, :]
        fill = ~measured & np.isfinite(mirror)
        Z = np.where(fill, mirror, Z)
        completed = fill
    # measures
    pool_pts = good & pool_mask
    if pool_pts.sum() >= 3:
        px, py = xy[pool_pts, 0], xy[pool_pts, 1]
        width = 2.0 * float(np.max(np.abs(py - y0)))
        length = float(px.max() - px.min())
    else:
        width = length = float("nan")
    depth = cfg.plate_z_mm - float(centre[2])
    return PoolSurface(
        x_axis, y_axis, Z, measured, completed, P, zs, wts, centre, y0, cfg.plate_z_mm, depth, width, length,
        window, {"points": n, "robust_rejected": int((~good).sum()), "window_mm": window,
                 "measured_nodes": int(measured.sum()), "completed_nodes": int(completed.sum())},
    )
