"""Pool surface from the triangulated points (paper 002 section 7.1).

* **LOWESS** (locally weighted regression, Cleveland 1979) in two dimensions: at every query
  (x, y) the heights of the neighbouring points are fitted by a local polynomial in (dx, dy)
  with tricube weights w = (1 - (d / h)^3)^3 and the estimate is its constant term. Degree 2
  (quadratic, the default) has no curvature bias on the bowl of the pool (a local plane reads
  a concave bowl ~0.02 mm too high); degree 1 (plane) is available. The paper's window is 6 px;
  it is converted to mm with the image scale at the pool (``mm_per_px``), and because a window
  must hold enough points for the fit, the bandwidth is h = max(window, distance to the
  ``min_points``-th neighbour) (LOWESS's usual nearest-neighbour span as a floor). Two robust
  iterations re-weight the points by the bisquare of their residuals (6 x the median absolute
  residual), which removes the remaining mismatches and spatter droplets that sit above the
  surface. Where the nearest point is farther than ``max_gap_mm`` nothing is estimated (NaN): no
  surface is invented over gaps.
* **Pool centre and symmetry plane**: the paper takes the point of the cloud with the smallest
  z, (x0, y0, z0), and mirrors about y = y0. The bottom of a pool is flat, so that single point
  wanders by a few tenths of a mm with the noise (and a hidden part of the bottom biases it);
  here it only starts the search: y0 is the plane within ``symmetry_search_mm`` about which the
  measured surface is most symmetric (least mean |z(x, y) - z(x, 2 y0 - y)|), and (x0, z0) the
  lowest point of the surface profile along y = y0.
* **Symmetric completion**: the LOWESS grid is resampled onto a grid symmetric about y = y0 and
  every node with no estimate takes the value of its mirror node (x, 2 y0 - y) when that one has
  one; those nodes are flagged ``completed``.
* **Measures**: depth = plate level - z0 (the plate level is the world z = 0 of the preset
  calibration by default: the technician sets the red origin dot at the plate surface, as in the
  paper, whose tracer heights are absolute z); width = 2 max |y - y0| (symmetric, like the
  completion) and length = x extent of the robust pool points (those inside the pool region of
  the image).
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
    min_points: int = 20            #: the bandwidth covers at least this many points
    degree: int = 2                 #: local polynomial degree (2: quadratic, no curvature bias)
    robust_iterations: int = 2
    grid_mm: float = 0.2            #: node spacing of the surface grid
    max_gap_mm: float = 0.5         #: no estimate farther than this from every point
    plate_z_mm: float = 0.0         #: world z of the plate surface (depth reference)
    symmetry_search_mm: float = 1.5 #: the symmetry plane is searched this far around the lowest point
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


@dataclass
class Neighbourhoods:
    """Nearest points of every query (distances (Q, k), indices (Q, k), ascending), reusable
    across the robust iterations of LOWESS (same points, new weights).

    Only the points inside the tricube window get a weight: the window is the larger of
    ``window`` and the distance to the k-th neighbour, so k = ``min_points`` neighbours are
    all that is needed unless a window holds more; for those queries (dense clouds) the search
    is repeated with ``dense_factor`` times more neighbours until it covers the window, so every
    point inside counts. Padding: distance inf, index 0 (weight 0).
    """

    dist: np.ndarray
    idx: np.ndarray
    #: per-query geometry of the last lowess_2d call (offsets, kernel, quadratic basis), reused
    #: while the same points and queries are fitted again with new robustness weights
    cache: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def build(cls, tree: cKDTree, query_xy: np.ndarray, k: int, n_points: int,
              window: float = 0.0, dense_factor: int = 4) -> "Neighbourhoods":
        q = np.asarray(query_xy, float).reshape(-1, 2)
        k = int(min(n_points, k))
        dist, idx = tree.query(q, k=k)
        dist = np.asarray(dist, float).reshape(len(q), -1)
        idx = np.asarray(idx).reshape(len(q), -1)
        dense = np.flatnonzero(dist[:, -1] < window) if window > 0 and k < n_points else np.zeros(0, int)
        k2 = k
        while len(dense) and k2 < n_points:
            # windows holding more than k2 points: search again, wider, until each window is
            # covered (the last neighbour lies outside it) or every point is in
            k2 = int(min(n_points, dense_factor * k2))
            d2, i2 = tree.query(q[dense], k=k2)
            d2, i2 = np.asarray(d2, float).reshape(len(dense), -1), np.asarray(i2).reshape(len(dense), -1)
            D = np.full((len(q), k2), np.inf)
            I = np.zeros((len(q), k2), idx.dtype)
            D[:, :dist.shape[1]], I[:, :dist.shape[1]] = dist, idx
            D[dense], I[dense] = d2, i2
            dist, idx = D, I
            dense = dense[d2[:, -1] < window]
        return cls(dist, np.where(np.isfinite(dist), idx, 0))


def lowess_2d(
    pts_xy: np.ndarray,
    z: np.ndarray,
    query_xy: np.ndarray,
    window_mm: float,
    min_points: int = 10,
    weights: np.ndarray | None = None,
    max_gap_mm: float = np.inf,
    tree: cKDTree | None = None,
    nbrs: Neighbourhoods | None = None,
    degree: int = 1,
) -> np.ndarray:
    """Local linear (``degree`` 1) or quadratic (2) regression of z(x, y) at the query points
    (Q, 2) -> (Q,) (NaN: no support).

    Tricube kernel of bandwidth h = max(window_mm, distance to the min_points-th neighbour);
    ``weights`` (N,) multiply the kernel (robustness weights). Units are whatever the
    coordinates are in (mm for the surface, px for image fields).
    """
    P = np.asarray(pts_xy, float)
    Q = np.asarray(query_xy, float).reshape(-1, 2)
    z = np.asarray(z, float)
    n = len(P)
    out = np.full(len(Q), np.nan)
    if n < 3 or len(Q) == 0:
        return out
    w_pt = np.ones(n) if weights is None else np.asarray(weights, float)
    if nbrs is None:
        tree = tree or cKDTree(P)
        nbrs = Neighbourhoods.build(tree, Q, max(min_points, 3), n, window_mm)
    dist, idx = nbrs.dist, nbrs.idx
    # geometry of the neighbourhoods (kernel, offsets, quadratic basis): the same for every
    # robust iteration, so computed once per (points, queries, window)
    geo = nbrs.cache.get("geometry")
    if geo is None or geo[0] is not pts_xy or geo[1] is not query_xy or geo[2] != (window_mm, min_points):
        kk = min(max(min_points, 3), dist.shape[1]) - 1
        h = np.maximum(window_mm, dist[:, kk]) * 1.0001
        u = np.minimum(dist / h[:, None], 1.0)
        kern = (1 - u**3) ** 3
        dx = P[idx, 0] - Q[:, :1]
        dy = P[idx, 1] - Q[:, 1:2]
        geo = (pts_xy, query_xy, (window_mm, min_points), kern, dx, dy, {})
        nbrs.cache["geometry"] = geo
    kern, dx, dy, extra = geo[3:]
    w = kern * w_pt[idx]
    zz = z[idx]
    support = (w.sum(1) > 1e-9) & (dist[:, 0] <= max_gap_mm)
    if degree == 2:
        # weighted normal equations of z = c0 + c1 dx + c2 dy + c3 dx^2 + c4 dx dy + c5 dy^2:
        # A = B^T W B, rhs = B^T W z per query (batched matrix products)
        B = extra.get("B")
        if B is None:
            B = extra["B"] = np.stack([np.ones_like(dx), dx, dy, dx * dx, dx * dy, dy * dy], -1)   # (Q, k, 6)
        BwT = (B * w[..., None]).transpose(0, 2, 1)                                 # (Q, 6, k)
        A = BwT @ B
        rhs = (BwT @ zz[..., None])[..., 0]
        tr = np.trace(A, axis1=1, axis2=2)
        A += (1e-9 * tr)[:, None, None] * np.eye(6)
        okq = support & ((w > 0).sum(1) >= 6)
        out = np.full(len(Q), np.nan)
        if okq.any():
            sol = np.linalg.solve(A[okq], rhs[okq][..., None])[..., 0]
            out[okq] = sol[:, 0]
        # fall back to the local linear fit where the quadratic is under-determined
        lin = support & ~okq
        if lin.any():
            out[lin] = lowess_2d(P, z, Q[lin], window_mm, min_points, weights, max_gap_mm,
                                 nbrs=Neighbourhoods(dist[lin], idx[lin]), degree=1)
        return out
    wx, wy = w * dx, w * dy
    # weighted normal equations of z = a + b dx + c dy, solved by Cramer's rule
    S0, Sx, Sy = w.sum(1), wx.sum(1), wy.sum(1)
    Sxx, Syy, Sxy = (wx * dx).sum(1), (wy * dy).sum(1), (wx * dy).sum(1)
    Sz, Sxz, Syz = (w * zz).sum(1), (wx * zz).sum(1), (wy * zz).sum(1)
    det = S0 * (Sxx * Syy - Sxy * Sxy) - Sx * (Sx * Syy - Sxy * Sy) + Sy * (Sx * Sxy - Sxx * Sy)
    num = Sz * (Sxx * Syy - Sxy * Sxy) - Sx * (Sxz * Syy - Sxy * Syz) + Sy * (Sxz * Sxy - Sxx * Syz)
    scale = np.maximum(Sxx + Syy, 1e-30)
    good = support & (np.abs(det) > 1e-9 * S0 * scale * scale / np.maximum(S0, 1e-12))
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(good, num / det, np.where(support, Sz / np.maximum(S0, 1e-12), np.nan))
    return out


def _resample_rows(y_src: np.ndarray, Z: np.ndarray, y_new: np.ndarray) -> np.ndarray:
    """Linear interpolation of the grid rows at new y (NaN propagates; outside: NaN)."""
    g = y_src[1] - y_src[0] if len(y_src) > 1 else 1.0
    f = (np.asarray(y_new) - y_src[0]) / g
    i0 = np.floor(f).astype(int)
    t = (f - i0)[:, None]
    ok = (i0 >= 0) & (i0 < len(y_src) - 1)
    i0c = np.clip(i0, 0, max(len(y_src) - 2, 0))
    if len(y_src) < 2:
        return np.full((len(y_new), Z.shape[1]), np.nan)
    out = (1 - t) * Z[i0c] + t * Z[i0c + 1]
    out[~ok] = np.nan
    # an exact hit on the last row
    last = np.isclose(f, len(y_src) - 1)
    out[last] = Z[-1]
    return out


def _symmetry_plane(x: np.ndarray, y: np.ndarray, Z: np.ndarray, y_start: float, search_mm: float) -> float:
    """y0 minimising the mean |Z(x, y) - Z(x, 2 y0 - y)| over nodes measured on both sides.

    The candidates are half a grid step apart, so every candidate's mirror rows 2 y0 - y fall
    at the same fraction t between two grid rows: the grid is interpolated at that fraction
    once, and each candidate's mirror image is a reversed run of those rows (vectorised over
    all candidates).
    """
    if len(y) < 5:
        return y_start
    g = y[1] - y[0]
    cands = y_start + np.arange(-search_mm, search_mm + 1e-9, g / 2)
    ny = len(y)
    # mirror of row i for candidate j: fractional row index c + j - i
    c = (2 * cands[0] - 2 * y[0]) / g
    n0 = int(np.floor(c + 1e-9))
    t = c - n0
    if t < 1e-9:
        t = 0.0
    Zt = (1 - t) * Z[:-1] + t * Z[1:] if t > 0 else Z[:-1]
    Zt = np.concatenate([Zt, Z[-1:] if t == 0 else np.full((1, Z.shape[1]), np.nan)])   # row ny-1 exact only if t = 0
    J = len(cands)
    m = n0 + np.arange(J)[:, None] - np.arange(ny)[None, :]          # (J, ny) source row of the mirror
    inside = (m >= 0) & (m <= ny - 1)
    M = Zt[np.clip(m, 0, ny - 1)]                                     # (J, ny, nx)
    M[~inside] = np.nan
    far = np.abs(y[None, :] - cands[:, None]) > g                      # (J, ny)
    both = np.isfinite(M) & np.isfinite(Z)[None] & far[..., None]
    cnt = both.sum(axis=(1, 2))
    diff = np.where(both, np.abs(np.nan_to_num(M) - np.nan_to_num(Z)[None]), 0.0).sum(axis=(1, 2))
    need = max(30, 0.15 * np.isfinite(Z).sum())
    cost = np.where(cnt >= need, diff / np.maximum(cnt, 1), np.inf)
    if not np.isfinite(cost).any():
        return y_start
    k = int(np.argmin(cost))
    if 0 < k < len(cands) - 1 and np.all(np.isfinite(cost[k - 1:k + 2])):
        c0, c1, c2 = cost[k - 1:k + 2]
        den = c0 - 2 * c1 + c2
        if den > 0:
            return float(cands[k] + 0.5 * (c0 - c2) / den * (cands[1] - cands[0]))
    return float(cands[k])


def _lowest_on_line(x: np.ndarray, y: np.ndarray, Z: np.ndarray, y0: float, fallback: np.ndarray) -> np.ndarray:
    """The lowest point (x0, y0, z0) of the surface profile along the symmetry line y = y0."""
    prof = _resample_rows(y, Z, np.array([y0]))[0]
    if not np.isfinite(prof).any():
        return np.array([fallback[0], y0, fallback[2]])
    j = int(np.nanargmin(prof))
    # vertex of a parabola fitted to the profile within +-1 mm of its minimum (the flat bottom)
    sel = np.isfinite(prof) & (np.abs(x - x[j]) <= 1.0)
    if sel.sum() >= 7:
        t = x[sel] - x[j]
        c2, c1, c0 = np.polyfit(t, prof[sel], 2)
        if c2 > 0:
            tv = -c1 / (2 * c2)
            if abs(tv) <= 1.0:
                return np.array([x[j] + tv, y0, c0 + c1 * tv + c2 * tv * tv])
    return np.array([x[j], y0, prof[j]])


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
    nb_pts = Neighbourhoods.build(tree, xy, max(cfg.min_points, 3), n, window)
    for it in range(cfg.robust_iterations + 1):
        # leave-in LOWESS at the points themselves (residuals for the robustness weights)
        zs = lowess_2d(xy, z, xy, window, cfg.min_points, wts, nbrs=nb_pts, degree=cfg.degree)
        if it == cfg.robust_iterations:
            break
        r = z - zs
        s = np.nanmedian(np.abs(r[wts > 0])) if np.any(wts > 0) else 0.0
        s = max(float(s), 1e-4)
        u = np.clip(r / (6.0 * s), -1, 1)
        wts = np.where(np.isfinite(u), (1 - u**2) ** 2, 0.0)
    good = (wts > 0.05) & np.isfinite(zs)
    # 1. LOWESS on a regular grid over the data
    g = cfg.grid_mm
    xs_pts, ys_pts = xy[good, 0], xy[good, 1]
    x_lo, x_hi = float(xs_pts.min()), float(xs_pts.max())
    y_lo, y_hi = float(ys_pts.min()), float(ys_pts.max())
    nx = int(np.floor((x_hi - x_lo) / g)) + 1
    ny = int(np.floor((y_hi - y_lo) / g)) + 1
    if nx * ny > cfg.max_grid_nodes:
        s = np.sqrt(nx * ny / cfg.max_grid_nodes)
        return reconstruct_surface(points_mm, mm_per_px, SurfaceConfig(**{**cfg.__dict__, "grid_mm": g * s}),
                                   pool_mask if len(pool_mask) == len(points_mm) else None)
    x_axis = x_lo + g * np.arange(nx)
    y1 = y_lo + g * np.arange(ny)
    X, Y = np.meshgrid(x_axis, y1)
    q = np.column_stack([X.ravel(), Y.ravel()])
    gtree = cKDTree(xy[good])
    d1, _ = gtree.query(q, k=1, distance_upper_bound=cfg.max_gap_mm)   # nodes near a point only
    near = np.isfinite(d1)
    zq = np.full(len(q), np.nan)
    if near.any():
        zq[near] = lowess_2d(xy[good], z[good], q[near], window, cfg.min_points, wts[good], cfg.max_gap_mm,
                             tree=gtree, degree=cfg.degree)
    Z1 = zq.reshape(X.shape)
    # 2. pool centre: the lowest smoothed point (the paper) ...
    cand = np.flatnonzero(good & pool_mask) if np.any(good & pool_mask) else np.flatnonzero(good)
    i0 = cand[np.argmin(zs[cand])]
    lowest = np.array([xy[i0, 0], xy[i0, 1], zs[i0]])
    # ... whose plane y = y0 is the symmetry plane; y0 is refined to the plane about which the
    # measured surface is most symmetric (a lone lowest point wanders on the flat bottom)
    y0 = _symmetry_plane(x_axis, y1, Z1, float(lowest[1]), cfg.symmetry_search_mm) if cfg.symmetric_completion else float(lowest[1])
    centre = _lowest_on_line(x_axis, y1, Z1, y0, lowest)
    # 3. symmetric grid about y0, filled from the mirror where unmeasured
    if cfg.symmetric_completion:
        half = max(abs(y_hi - y0), abs(y0 - y_lo))
        ky = int(np.ceil(half / g))
        y_axis = y0 + g * np.arange(-ky, ky + 1)
        Z = _resample_rows(y1, Z1, y_axis)
        mirror = _resample_rows(y1, Z1, 2 * y0 - y_axis)
        measured = np.isfinite(Z)
        completed = ~measured & np.isfinite(mirror)
        Z = np.where(completed, mirror, Z)
    else:
        y_axis, Z = y1, Z1
        measured = np.isfinite(Z)
        completed = np.zeros_like(measured)
    # measures
    pool_pts = good & pool_mask
    if pool_pts.sum() >= 3:
        px, py = xy[pool_pts, 0], xy[pool_pts, 1]
        # symmetric about y0: a rim hidden on one side (arc glare) is completed by the other
        width = 2.0 * float(np.max(np.abs(py - y0))) if cfg.symmetric_completion else float(py.max() - py.min())
        length = float(px.max() - px.min())
    else:
        width = length = float("nan")
    depth = cfg.plate_z_mm - float(centre[2])
    return PoolSurface(
        x_axis, y_axis, Z, measured, completed, P, zs, wts, centre, y0, cfg.plate_z_mm, depth, width, length,
        window, {"points": n, "robust_rejected": int((~good).sum()), "window_mm": window,
                 "measured_nodes": int(measured.sum()), "completed_nodes": int(completed.sum())},
    )
