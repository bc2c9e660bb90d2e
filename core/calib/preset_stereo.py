"""Preset coordinate-system ("dot-matrix") stereo calibration and triangulation (paper 002, sec. 3).

The calibration is a lookup, not a camera model: for every stage plane y_p (e.g. -10.0 ... +10.0 mm
in 0.5 mm steps) and every camera, the pixel centroids of the indexed dots (a, b) whose world
coordinates are [a * pitch, y_p, b * pitch] (world frame: see ``core.sim.stereo_rig``; x and z
span the target, y along the stage motion). Lens distortion and perspective are never modelled:
they are sampled by the dots.

Reconstruction of a pixel pair (P1 in the left image, P2 in the right image):

1. **Eq. 1, per plane and camera.** The 4 calibrated dots nearest to P1 in the image, A..D, with
   pixels (X_k, Y_k) and world (x_k, z_k), give the world point P'_p = (x', z') on plane y_p.
   The paper writes ``[x; z] = W_(2x4) * Pix_(2x4)^-1 * [X1; Y1]``; a 2x4 matrix has no inverse
   and a purely linear map has no offset, so we solve it in homogeneous form as a
   **least-squares affine map**: find M (2x3) minimising ||M [X_k - X1; Y_k - Y1; 1] - [x_k; z_k]||
   over the 4 dots (normal equations of the 3x4 system, i.e. ``W * pinv([Pix - P1; 1])``, solved
   in closed form by Cramer's rule, vectorised), then P' = M [0; 0; 1], the offset term. With 4
   dots the fit is over-determined by one: it averages the dots' centroid errors and is exact for
   any locally affine mapping. Degenerate (collinear) neighbour sets and pixels outside a plane's
   dotted area give NaN for that plane.
   The 4 nearest dots are searched among the 4 x 4 grid cells around the pixel's approximate
   grid position (a homography per plane and camera, fitted when the lookup is built); where the
   grid is complete these are exactly the 4 nearest calibrated dots.
2. **Eq. 2.** D_p = ||P'_p - P''_p|| on every plane (P'' from the right pixel).
3. **Eq. 3-5.** The point lies between the two adjacent planes p1 < p2 whose sum D_p1 + D_p2 is
   smallest (planes where either pixel is not covered are skipped; the pair then spans the gap).
   The signed difference Delta(y) = P'(y) - P''(y) is linear in y along the two viewing rays
   and vanishes at the point, so the crossing is at
   ``lambda = Delta1 . (Delta1 - Delta2) / |Delta1 - Delta2|^2``, ``y = y_p1 + lambda (y_p2 - y_p1)``
   and (x, z) = (1 - lambda) mid_p1 + lambda mid_p2 with mid = (P' + P'') / 2 ("vector" mode,
   the default). The paper's Eq. 4 is this formula on the z component alone (its second term
   is printed with z'_yp2 where z'_yp1 is meant); Eq. 3 takes x = mid_p1 and Eq. 5 interpolates
   z between z'_p1 and z''_p2. ``interpolation="paper"`` reproduces Eq. 3-5 literally on the
   component that carries the disparity (z for a rig with a vertical baseline, x for a
   horizontal one); it is kept for comparison and is less accurate between planes.

File format: versioned JSON, see ``save`` and docs/preset-stereo.md.
"""
from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from core.calib.dots import PlaneDots
from core.errors import CalibrationError, CompatibilityError, InputError
from core.progress import Progress, report

SCHEMA_VERSION = 1
KIND = "preset_stereo"
SIDES = ("left", "right")

#: A pixel is covered by a plane when its 4 nearest dots are within this many cell diagonals.
COVER_DIAGONALS = 1.1
#: Largest gap (in units of the median plane step) the plane search may bridge.
MAX_GAP_STEPS = 3.0
#: Fraction of a plane step a point may lie beyond the first/last plane (extrapolation).
EXTRAPOLATE_STEPS = 0.5
#: Planes evaluated exactly around the coarse minimum in the "window" plane search.
_WINDOW = 4
_off = np.arange(-1, 3)
_D_B, _D_A = (m.ravel() for m in np.meshgrid(_off, _off, indexing="ij"))  # 16 candidate cells


@dataclass
class Triangulation:
    """Result of ``PresetStereoCalibration.triangulate_ex`` for N pixel pairs.

    Attributes:
        xyz: (N, 3) world mm; NaN rows where ``valid`` is False.
        valid: (N,) the pair was reconstructed inside the calibrated volume.
        residual_mm: (N,) |P' - P''| at the reconstructed y (0 for a perfect pair): a
            consistency measure of the match; large values mean a mismatch.
        plane_lo: (N,) index (into ``planes_y_mm``) of the lower bracketing plane, -1 if invalid.
        lam: (N,) interpolation fraction between the bracketing planes.
    """

    xyz: np.ndarray
    valid: np.ndarray
    residual_mm: np.ndarray
    plane_lo: np.ndarray
    lam: np.ndarray


@dataclass
class PresetStereoCalibration:
    """The dot-matrix lookup (see the module docstring).

    Attributes:
        planes_y_mm: (P,) stage positions of the used planes, ascending (mm).
        pitch_mm: dot pitch (mm).
        a_min, b_min: smallest dot indices stored; grids are indexed [p, b - b_min, a - a_min].
        grid_left, grid_right: (P, NB, NA, 2) dot centroids (px), NaN where not detected.
        image_size: (width, height) px of both cameras.
        camera_ids: {"left": id, "right": id}.
        meta: provenance and reports (plane list, refused planes, validation), JSON-able.
    """

    planes_y_mm: np.ndarray
    pitch_mm: float
    a_min: int
    b_min: int
    grid_left: np.ndarray
    grid_right: np.ndarray
    image_size: tuple[int, int] = (600, 500)
    camera_ids: dict = field(default_factory=lambda: {"left": "unknown", "right": "unknown"})
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.planes_y_mm = np.asarray(self.planes_y_mm, float).ravel()
        self.grid_left = np.asarray(self.grid_left, float)
        self.grid_right = np.asarray(self.grid_right, float)
        P = len(self.planes_y_mm)
        if P < 2:
            raise CalibrationError("The preset stereo calibration needs at least 2 usable planes.")
        if np.any(np.diff(self.planes_y_mm) <= 0):
            raise CalibrationError("The plane positions must be strictly increasing; two images have the same stage position.")
        for g in (self.grid_left, self.grid_right):
            if g.ndim != 4 or g.shape[0] != P or g.shape[3] != 2:
                raise CalibrationError(f"Dot grid has shape {g.shape}; expected ({P}, NB, NA, 2).")
        if self.grid_left.shape != self.grid_right.shape:
            raise CalibrationError("Left and right dot grids differ in shape.")
        self.image_size = (int(self.image_size[0]), int(self.image_size[1]))
        self._prepare()

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_planes(
        cls,
        planes_y_mm: Sequence[float],
        left: Sequence[PlaneDots],
        right: Sequence[PlaneDots],
        pitch_mm: float = 1.0,
        image_size: tuple[int, int] = (600, 500),
        camera_ids: dict | None = None,
        meta: dict | None = None,
    ) -> "PresetStereoCalibration":
        """Build the lookup from indexed dots per plane (same order as ``planes_y_mm``)."""
        if not (len(planes_y_mm) == len(left) == len(right)):
            raise InputError(
                f"{len(planes_y_mm)} plane positions but {len(left)} left and {len(right)} right dot sets; "
                "every plane needs one left and one right image."
            )
        order = np.argsort(np.asarray(planes_y_mm, float))
        ys = np.asarray(planes_y_mm, float)[order]
        left = [left[i] for i in order]
        right = [right[i] for i in order]
        all_idx = np.concatenate([d.index for d in list(left) + list(right) if len(d.index)] or [np.zeros((0, 2), int)])
        if len(all_idx) == 0:
            raise CalibrationError("No indexed dots in any plane; nothing to calibrate.")
        a_min, b_min = all_idx.min(axis=0)
        a_max, b_max = all_idx.max(axis=0)
        shape = (len(ys), int(b_max - b_min + 1), int(a_max - a_min + 1), 2)
        grids = []
        for dots in (left, right):
            g = np.full(shape, np.nan)
            for p, d in enumerate(dots):
                if len(d.index):
                    g[p, d.index[:, 1] - b_min, d.index[:, 0] - a_min] = d.uv
            grids.append(g)
        return cls(ys, float(pitch_mm), int(a_min), int(b_min), grids[0], grids[1], tuple(image_size),
                   dict(camera_ids or {"left": "unknown", "right": "unknown"}), dict(meta or {}))

    # ------------------------------------------------------------------ derived tables
    @property
    def n_planes(self) -> int:
        return len(self.planes_y_mm)

    @property
    def grid_shape(self) -> tuple[int, int]:
        """(NB, NA): rows and columns of the stored index grid."""
        return self.grid_left.shape[1], self.grid_left.shape[2]

    def grid(self, side: str) -> np.ndarray:
        return {"left": self.grid_left, "right": self.grid_right}[side]

    def _prepare(self) -> None:
        """Per plane and camera: homography px -> (a, b) and the cell diagonal (px)."""
        P = self.n_planes
        NB, NA = self.grid_shape
        bb, aa = np.meshgrid(np.arange(NB) + self.b_min, np.arange(NA) + self.a_min, indexing="ij")
        self._ab_world = np.stack([aa * self.pitch_mm, bb * self.pitch_mm], axis=-1).astype(float)  # (NB, NA, 2)
        self._flat_ab = (self._ab_world[..., 0].ravel().copy(), self._ab_world[..., 1].ravel().copy())
        self._flat_grid = {side: (np.ascontiguousarray(self.grid(side)[..., 0]).ravel(),
                                  np.ascontiguousarray(self.grid(side)[..., 1]).ravel()) for side in SIDES}
        self._H: dict[str, np.ndarray] = {}
        self._diag: dict[str, np.ndarray] = {}
        self._ok: dict[str, np.ndarray] = {}
        for side in SIDES:
            g = self.grid(side)
            H = np.zeros((P, 3, 3))
            diag = np.full(P, np.nan)
            ok = np.zeros(P, bool)
            for p in range(P):
                m = np.isfinite(g[p, ..., 0])
                if m.sum() < 6:
                    continue
                src = g[p][m].astype(np.float64)
                dst = np.column_stack([aa[m], bb[m]]).astype(np.float64)
                Hp, _ = cv2.findHomography(src, dst, 0)
                if Hp is None:
                    continue
                H[p] = Hp
                da = np.linalg.norm(g[p, :, 1:] - g[p, :, :-1], axis=-1)
                db = np.linalg.norm(g[p, 1:, :] - g[p, :-1, :], axis=-1)
                sa, sb = np.nanmedian(da), np.nanmedian(db)
                if np.isfinite(sa) and np.isfinite(sb):
                    diag[p] = float(np.hypot(sa, sb))
                    ok[p] = True
            self._H[side], self._diag[side], self._ok[side] = H, diag, ok

    # ------------------------------------------------------------------ Eq. 1
    def map_points(self, uv: np.ndarray, side: str, plane_idx: np.ndarray) -> np.ndarray:
        """Eq. 1 for pixels ``uv`` (N, 2) of camera ``side``, each on its own plane ``plane_idx`` (N,).

        Returns world (x, z) (N, 2) mm on those planes; NaN where the pixel is not covered by
        the plane's dots (its 4 nearest dots farther than ``COVER_DIAGONALS`` cell diagonals,
        or collinear).
        """
        uv = np.asarray(uv, float).reshape(-1, 2)
        p = np.asarray(plane_idx, int).ravel()
        N = len(uv)
        NB, NA = self.grid_shape
        out = np.full((N, 2), np.nan)
        if N == 0:
            return out
        H = self._H[side][p]  # (N, 3, 3)
        q = np.einsum("nij,nj->ni", H, np.column_stack([uv, np.ones(N)]))
        with np.errstate(divide="ignore", invalid="ignore"):
            fa = q[:, 0] / q[:, 2] - self.a_min
            fb = q[:, 1] / q[:, 2] - self.b_min
        good = self._ok[side][p] & np.isfinite(fa) & np.isfinite(fb) & (fa > -3) & (fa < NA + 2) & (fb > -3) & (fb < NB + 2)
        ia = np.floor(np.where(good, fa, -10)).astype(int)[:, None] + _D_A[None, :]
        ib = np.floor(np.where(good, fb, -10)).astype(int)[:, None] + _D_B[None, :]
        inr = (ia >= 0) & (ia < NA) & (ib >= 0) & (ib < NB)
        iac, ibc = np.clip(ia, 0, NA - 1), np.clip(ib, 0, NB - 1)
        cell = ibc * NA + iac  # (N, 16) cell number within a plane
        flat_g = self._flat_grid[side]
        cu = flat_g[0].take(p[:, None] * (NB * NA) + cell)  # candidate dots (N, 16)
        cv_ = flat_g[1].take(p[:, None] * (NB * NA) + cell)
        du, dv = cu - uv[:, :1], cv_ - uv[:, 1:]
        d2 = du * du + dv * dv
        d2[~inr | np.isnan(d2)] = np.inf
        k4 = np.argpartition(d2, 3, axis=1)[:, :4]  # the 4 nearest calibrated dots
        d2k = np.take_along_axis(d2, k4, 1)
        s = np.where(self._ok[side][p], self._diag[side][p], 1.0)
        covered = good & np.all(d2k <= (COVER_DIAGONALS * s[:, None]) ** 2, axis=1)
        ck = np.take_along_axis(cell, k4, 1)
        pix = np.stack([np.take_along_axis(du, k4, 1), np.take_along_axis(dv, k4, 1)], axis=-1)  # (N, 4, 2) offsets
        wld = np.stack([self._flat_ab[0].take(ck), self._flat_ab[1].take(ck)], axis=-1)  # (N, 4, 2)
        with np.errstate(invalid="ignore"):
            xz, det_ok = _affine_at_origin(pix / s[:, None, None], wld)
        ok = covered & det_ok
        out[ok] = xz[ok]
        return out

    def map_to_planes(self, uv: np.ndarray, side: str, planes: np.ndarray | None = None) -> np.ndarray:
        """Eq. 1: world (x, z) on every plane of pixels ``uv`` (N, 2) of camera ``side``.

        Returns (N, P, 2) mm, NaN where the pixel is outside a plane's calibrated dots.
        ``planes``: optional boolean mask (P,) of planes to use (others are NaN).
        """
        uv = np.asarray(uv, float).reshape(-1, 2)
        N, P = len(uv), self.n_planes
        pidx = np.broadcast_to(np.arange(P)[None, :], (N, P))
        out = self.map_points(np.repeat(uv, P, axis=0), side, pidx.ravel()).reshape(N, P, 2)
        if planes is not None:
            out[:, ~np.asarray(planes, bool)] = np.nan
        return out

    def approx_map_to_planes(self, uv: np.ndarray, side: str) -> np.ndarray:
        """Coarse Eq. 1 by each plane's homography (N, P, 2) mm: used only to find the planes
        around the point before the exact 4-nearest-dot evaluation (``search="window"``)."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        q = np.einsum("pij,nj->npi", self._H[side], np.column_stack([uv, np.ones(len(uv))]))
        with np.errstate(divide="ignore", invalid="ignore"):
            ab = q[..., :2] / q[..., 2:3] * self.pitch_mm
        ab[:, ~self._ok[side]] = np.nan
        return ab

    # ------------------------------------------------------------------ Eq. 2-5
    def triangulate_ex(
        self,
        uv_left: np.ndarray,
        uv_right: np.ndarray,
        interpolation: str = "vector",
        exclude_planes: Sequence[int] = (),
        search: str = "window",
        chunk: int = 20000,
    ) -> Triangulation:
        """Triangulate pixel pairs (N, 2) + (N, 2) px -> ``Triangulation`` (world mm).

        Args:
            interpolation: "vector" (default, exact between planes for straight rays) or
                "paper" (Eq. 3-5 literally, see the module docstring).
            exclude_planes: plane indices left out (leave-one-plane-out validation).
            search: "all" evaluates Eq. 1 and Eq. 2 on every plane, as the paper describes;
                "window" (default, ~8x faster) first locates the D_p minimum with each plane's
                homography and then evaluates Eq. 1-2 exactly on the 4 planes around it. Both
                give the same bracketing planes wherever the homography is within a plane step
                of the dot mapping (the tests compare them).
        """
        if interpolation not in ("vector", "paper"):
            raise InputError(f"Unknown interpolation '{interpolation}'; use 'vector' or 'paper'.")
        if search not in ("window", "all"):
            raise InputError(f"Unknown plane search '{search}'; use 'window' or 'all'.")
        uv_l = np.asarray(uv_left, float).reshape(-1, 2)
        uv_r = np.asarray(uv_right, float).reshape(-1, 2)
        if len(uv_l) != len(uv_r):
            raise InputError(f"{len(uv_l)} left pixels but {len(uv_r)} right pixels; give them in pairs.")
        use = np.ones(self.n_planes, bool)
        use[list(exclude_planes)] = False
        if use.sum() < 2:
            raise CalibrationError(f"Only {int(use.sum())} plane(s) left after excluding {list(exclude_planes)}; "
                                   "triangulation needs at least 2.")
        if len(uv_l) == 0:
            z = np.zeros(0)
            return Triangulation(np.zeros((0, 3)), np.zeros(0, bool), z, np.zeros(0, int), z)
        parts = [self._triangulate_chunk(uv_l[i:i + chunk], uv_r[i:i + chunk], interpolation, use, search)
                 for i in range(0, len(uv_l), chunk)]
        return Triangulation(*(np.concatenate([getattr(t, f) for t in parts]) for f in
                               ("xyz", "valid", "residual_mm", "plane_lo", "lam")))

    def triangulate(self, uv_left: np.ndarray, uv_right: np.ndarray) -> np.ndarray:
        """Pixel pairs uv_left (N, 2), uv_right (N, 2) px -> (N, 3) world mm (NaN: outside volume)."""
        return self.triangulate_ex(uv_left, uv_right).xyz

    def _candidate_planes(self, uv_l, uv_r, use, search) -> np.ndarray:
        """(N, W) ascending indices of the planes to evaluate exactly for each pair.

        Only planes in ``use`` are candidates; "window" keeps the ``_WINDOW`` used planes
        around the coarse (homography) minimum of D_p1 + D_p2.
        """
        N = len(uv_l)
        U = np.flatnonzero(use)
        if search == "all" or len(U) <= _WINDOW:
            return np.broadcast_to(U[None, :], (N, len(U)))
        d = self.approx_map_to_planes(uv_l, "left")[:, U] - self.approx_map_to_planes(uv_r, "right")[:, U]
        D = np.sqrt((d**2).sum(-1))
        D = np.where(np.isfinite(D), D, np.inf)
        k = np.argmin(D[:, :-1] + D[:, 1:], axis=1)
        start = np.clip(k - (_WINDOW // 2 - 1), 0, len(U) - _WINDOW)
        return U[start[:, None] + np.arange(_WINDOW)[None, :]]

    def _triangulate_chunk(self, uv_l, uv_r, interpolation, use, search) -> Triangulation:
        N, P = len(uv_l), self.n_planes
        pidx = self._candidate_planes(uv_l, uv_r, use, search)  # (N, W)
        W = pidx.shape[1]
        flat = pidx.ravel()
        Pl = self.map_points(np.repeat(uv_l, W, axis=0), "left", flat).reshape(N, W, 2)
        Pr = self.map_points(np.repeat(uv_r, W, axis=0), "right", flat).reshape(N, W, 2)
        delta = Pl - Pr  # (N, W, 2)
        D = np.sqrt((delta**2).sum(-1))  # Eq. 2
        valid_p = np.isfinite(D) & use[pidx]
        ys_all = self.planes_y_mm
        ys = ys_all[pidx]  # (N, W)
        # next valid window slot after each slot: reverse running minimum of valid slot numbers
        slot = np.where(valid_p, np.arange(W)[None, :], W)
        nxt = np.minimum.accumulate(slot[:, ::-1], axis=1)[:, ::-1]
        nxt = np.concatenate([nxt[:, 1:], np.full((N, 1), W)], axis=1)
        has_next = nxt < W
        nxt_c = np.minimum(nxt, W - 1)
        step = float(np.median(np.diff(ys_all)))
        gap_ok = (np.take_along_axis(ys, nxt_c, 1) - ys) <= MAX_GAP_STEPS * step + 1e-9
        Dn = np.take_along_axis(D, nxt_c, 1)
        S = np.where(valid_p & has_next & gap_ok, D + Dn, np.inf)  # D_p1 + D_p2
        s1 = np.argmin(S, axis=1)
        r = np.arange(N)
        found = np.isfinite(S[r, s1])
        s2 = nxt_c[r, s1]
        p1, p2 = pidx[r, s1], pidx[r, s2]
        d1, d2 = delta[r, s1], delta[r, s2]
        m1 = 0.5 * (Pl[r, s1] + Pr[r, s1])
        m2 = 0.5 * (Pl[r, s2] + Pr[r, s2])
        y1, y2 = ys_all[p1], ys_all[p2]
        dd = d1 - d2
        with np.errstate(divide="ignore", invalid="ignore"):
            if interpolation == "vector":
                lam = (d1 * dd).sum(1) / (dd**2).sum(1)
                xz = m1 + lam[:, None] * (m2 - m1)
            else:
                # Eq. 3-5 on the component carrying the disparity (z in the paper).
                k = np.where(np.abs(dd[:, 1]) >= np.abs(dd[:, 0]), 1, 0)
                o = 1 - k
                w1 = -d2[r, k]  # (z'_p2 - z''_p2) of Eq. 4, sign-normalised
                w2 = d1[r, k]   # (z''_p1 - z'_p1)
                lam = w2 / (w1 + w2)
                xz = np.empty((N, 2))
                xz[r, k] = (1 - lam) * Pl[r, s1, k] + lam * Pr[r, s2, k]  # Eq. 5
                xz[r, o] = m1[r, o]  # Eq. 3
        y = y1 + lam * (y2 - y1)
        resid = np.sqrt(((d1 + lam[:, None] * (d2 - d1)) ** 2).sum(1))
        span = np.maximum(y2 - y1, 1e-9)
        used = np.flatnonzero(use)
        first, last = (used[0], used[-1]) if len(used) else (0, P - 1)
        # beyond the first / last plane: at most EXTRAPOLATE_STEPS steps; between planes: half a span
        lo_ext = np.where(p1 == first, EXTRAPOLATE_STEPS * step / span, 0.5)
        hi_ext = np.where(p2 == last, EXTRAPOLATE_STEPS * step / span, 0.5)
        with np.errstate(invalid="ignore"):
            valid = found & np.isfinite(lam) & (lam >= -lo_ext) & (lam <= 1 + hi_ext) & np.all(np.isfinite(xz), 1)
        xyz = np.column_stack([xz[:, 0], y, xz[:, 1]])
        xyz[~valid] = np.nan
        resid = np.where(valid, resid, np.nan)
        return Triangulation(xyz, valid, resid, np.where(valid, p1, -1), np.where(valid, lam, np.nan))

    # ------------------------------------------------------------------ summaries
    def dots_world(self, side: str | None = None) -> np.ndarray:
        """World points (M, 3) of the stored dots (seen by ``side``, or by both when None)."""
        if side is None:
            m = np.isfinite(self.grid_left[..., 0]) & np.isfinite(self.grid_right[..., 0])
        else:
            m = np.isfinite(self.grid(side)[..., 0])
        p, ib, ia = np.nonzero(m)
        return np.column_stack([(ia + self.a_min) * self.pitch_mm, self.planes_y_mm[p], (ib + self.b_min) * self.pitch_mm])

    def common_dots(self, plane: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Dots of ``plane`` seen by both cameras: (uv_left, uv_right, world) (M, 2), (M, 2), (M, 3)."""
        m = np.isfinite(self.grid_left[plane, ..., 0]) & np.isfinite(self.grid_right[plane, ..., 0])
        ib, ia = np.nonzero(m)
        w = np.column_stack([(ia + self.a_min) * self.pitch_mm, np.full(len(ia), self.planes_y_mm[plane]),
                             (ib + self.b_min) * self.pitch_mm])
        return self.grid_left[plane][m], self.grid_right[plane][m], w

    def check_image_size(self, size: tuple[int, int], what: str = "image") -> None:
        """Raise CompatibilityError when a (w, h) image size differs from the calibrated one."""
        if tuple(int(s) for s in size) != self.image_size:
            raise CompatibilityError(
                f"The {what} is {size[0]}x{size[1]} px but the preset stereo calibration was made at "
                f"{self.image_size[0]}x{self.image_size[1]} px. Use the cameras at the calibrated resolution "
                "(same region of interest), or recalibrate."
            )

    # ------------------------------------------------------------------ file I/O
    def to_dict(self) -> dict:
        """JSON-able dict (schema in docs/preset-stereo.md)."""
        dots = {}
        for side in SIDES:
            g = self.grid(side)
            per_plane = []
            for p in range(self.n_planes):
                ib, ia = np.nonzero(np.isfinite(g[p, ..., 0]))
                uv = g[p, ib, ia]
                per_plane.append([[int(a + self.a_min), int(b + self.b_min), round(float(u), 4), round(float(v), 4)]
                                  for a, b, (u, v) in zip(ia, ib, uv)])
            dots[side] = per_plane
        return {
            "schema_version": SCHEMA_VERSION,
            "kind": KIND,
            "created": self.meta.get("created") or _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "units": {"world": "mm", "pixels": "px (u = column, v = row, origin at the top-left pixel centre)"},
            "world_frame": "x, z in the target plane (x = a * pitch, left of the red dot seen from the cameras; "
                           "z = b * pitch, up), y = stage position (towards the cameras); origin = red dot at y = 0",
            "pitch_mm": self.pitch_mm,
            "image_size": list(self.image_size),
            "camera_ids": dict(self.camera_ids),
            "planes_y_mm": [float(y) for y in self.planes_y_mm],
            "grid": {"a_min": self.a_min, "b_min": self.b_min, "na": self.grid_shape[1], "nb": self.grid_shape[0]},
            "dots": dots,
            "meta": self.meta,
        }

    @classmethod
    def from_dict(cls, d: dict, source: str = "preset stereo calibration") -> "PresetStereoCalibration":
        if not isinstance(d, dict) or d.get("kind") != KIND:
            raise CompatibilityError(f"{source} is not a preset stereo calibration (kind is {d.get('kind') if isinstance(d, dict) else '?'}).")
        v = d.get("schema_version")
        if v != SCHEMA_VERSION:
            raise CompatibilityError(f"{source}: schema_version {v} is not supported (this Weldscope reads {SCHEMA_VERSION}); recalibrate or update Weldscope.")
        try:
            ys = np.asarray(d["planes_y_mm"], float)
            gi = d["grid"]
            a_min, b_min, na, nb = int(gi["a_min"]), int(gi["b_min"]), int(gi["na"]), int(gi["nb"])
            grids = []
            for side in SIDES:
                planes = d["dots"][side]
                if len(planes) != len(ys):
                    raise CompatibilityError(f"{source}: {len(planes)} {side} dot planes for {len(ys)} plane positions; the file is damaged.")
                g = np.full((len(ys), nb, na, 2), np.nan)
                for p, rows in enumerate(planes):
                    if rows:
                        arr = np.asarray(rows, float).reshape(-1, 4)
                        g[p, arr[:, 1].astype(int) - b_min, arr[:, 0].astype(int) - a_min] = arr[:, 2:4]
                grids.append(g)
            meta = dict(d.get("meta", {}))
            meta.setdefault("created", d.get("created"))
            return cls(ys, float(d["pitch_mm"]), a_min, b_min, grids[0], grids[1], tuple(d["image_size"]),
                       dict(d.get("camera_ids", {})), meta)
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise CompatibilityError(f"{source}: missing or malformed field ({exc!r}); the file is damaged or not a Weldscope file.") from None

    def save(self, path: str | Path) -> Path:
        """Write the versioned JSON atomically (an existing file is replaced only when complete)."""
        from core.io.atomic import write_json_atomic

        return write_json_atomic(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> "PresetStereoCalibration":
        """Read a file written by ``save``; raises InputError / CompatibilityError with a plain message."""
        path = Path(path)
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise InputError(f"Preset stereo calibration {path} does not exist. Run 'weldscope calibrate preset-stereo' first.") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"Preset stereo calibration {path} cannot be read as JSON: {exc}.") from None
        return cls.from_dict(d, source=str(path))


def _affine_at_origin(dpix: np.ndarray, wld: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares affine fit w ~ c + m1 dx + m2 dy over K points; return c and a conditioning flag.

    dpix: (N, K, 2) pixel offsets from the query pixel (scaled to ~1 per cell), wld: (N, K, 2).
    Solves the 3x3 normal equations by Cramer's rule for c only (both world coordinates).
    """
    dx, dy = dpix[..., 0], dpix[..., 1]
    n = dx.shape[1]
    S1, S2 = dx.sum(1), dy.sum(1)
    Sxx, Sxy, Syy = (dx * dx).sum(1), (dx * dy).sum(1), (dy * dy).sum(1)
    c00 = Sxx * Syy - Sxy * Sxy
    c01 = S1 * Syy - Sxy * S2
    c02 = S1 * Sxy - Sxx * S2
    det = n * c00 - S1 * c01 + S2 * c02
    out = np.empty(dx.shape[:1] + (2,))
    for j in range(2):
        w = wld[..., j]
        Sw, Swx, Swy = w.sum(1), (w * dx).sum(1), (w * dy).sum(1)
        det0 = Sw * c00 - S1 * (Swx * Syy - Sxy * Swy) + S2 * (Swx * Sxy - Sxx * Swy)
        with np.errstate(divide="ignore", invalid="ignore"):
            out[:, j] = det0 / det
    ok = np.abs(det) > 1e-3  # collinear neighbours have det ~ 0 (offsets are in cell units)
    return out, ok


def relative_distance_errors(xyz_est: np.ndarray, xyz_true: np.ndarray, min_separation_mm: float = 5.0,
                             max_pairs: int = 200000, seed: int = 0) -> np.ndarray:
    """Relative errors |d_est - d_true| / d_true of distances between validation points.

    This is how the paper's "relative error between the recovered and measured results" is
    read here: a measured length (the distance between two points at least
    ``min_separation_mm`` apart) against its true length. Pairs are all combinations, or a
    random subset of ``max_pairs``.
    """
    e = np.asarray(xyz_est, float)
    t = np.asarray(xyz_true, float)
    ok = np.all(np.isfinite(e), 1)
    e, t = e[ok], t[ok]
    n = len(e)
    if n < 2:
        return np.zeros(0)
    if n * (n - 1) // 2 <= max_pairs:
        i, j = np.triu_indices(n, 1)
    else:
        rng = np.random.default_rng(seed)
        i, j = rng.integers(0, n, max_pairs), rng.integers(0, n, max_pairs)
        keep = i != j
        i, j = i[keep], j[keep]
    dt = np.linalg.norm(t[i] - t[j], axis=1)
    de = np.linalg.norm(e[i] - e[j], axis=1)
    m = dt >= min_separation_mm
    return np.abs(de[m] - dt[m]) / dt[m]


def error_summary(xyz_est: np.ndarray, xyz_true: np.ndarray, min_separation_mm: float = 5.0) -> dict:
    """Absolute 3-D errors (mm) and relative length errors (%) of validation points."""
    e = np.asarray(xyz_est, float)
    t = np.asarray(xyz_true, float)
    ok = np.all(np.isfinite(e), 1)
    err = np.linalg.norm(e[ok] - t[ok], axis=1)
    rel = relative_distance_errors(e, t, min_separation_mm)
    axis = np.abs(e[ok] - t[ok])
    return {
        "n_points": int(len(t)),
        "n_reconstructed": int(ok.sum()),
        "mean_abs_error_mm": float(err.mean()) if len(err) else float("nan"),
        "rms_error_mm": float(np.sqrt((err**2).mean())) if len(err) else float("nan"),
        "max_abs_error_mm": float(err.max()) if len(err) else float("nan"),
        "mean_abs_error_xyz_mm": axis.mean(0).tolist() if len(err) else [float("nan")] * 3,
        "max_relative_error_pct": float(rel.max() * 100) if len(rel) else float("nan"),
        "mean_relative_error_pct": float(rel.mean() * 100) if len(rel) else float("nan"),
        "n_lengths": int(len(rel)),
        "min_length_mm": float(min_separation_mm),
    }


def validate_leave_one_plane_out(cal: PresetStereoCalibration, planes: Sequence[int] | None = None,
                                 progress: Progress | None = None) -> dict:
    """Validation from the calibration's own dots: leave each interior plane out in turn and
    reconstruct its dots (seen by both cameras, world position known) from the other planes.

    The held-out dots lie halfway between the remaining neighbouring planes (a 2-step gap), so
    this is a conservative check of the interpolation; no simulator truth is needed.
    """
    P = cal.n_planes
    planes = list(range(1, P - 1)) if planes is None else list(planes)
    est, true = [], []
    for k, p in enumerate(planes):
        report(progress, k / max(len(planes), 1), f"validating: {plane_label(p, P, float(cal.planes_y_mm[p]))} held out")
        ul, ur, w = cal.common_dots(p)
        if len(w) == 0:
            continue
        r = cal.triangulate_ex(ul, ur, exclude_planes=[p])
        est.append(r.xyz)
        true.append(w)
    if not est:
        return {"method": "leave-one-plane-out", "n_points": 0}
    s = error_summary(np.concatenate(est), np.concatenate(true))
    s["method"] = "leave-one-plane-out"
    s["held_out"] = [int(p) for p in planes]          # 0-based indices into cal.planes_y_mm
    s["held_out_y_mm"] = [float(cal.planes_y_mm[p]) for p in planes]
    return s


# ====================================================================== from images
@dataclass
class PlaneReport:
    """What happened to one stage plane: "used", "partial" (used) or "refused", and why.

    ``index`` is the 0-based position of the plane in the input (file order); people read
    ``number`` (1-based, "plane N of M") in the messages. ``messages`` agree with ``status``.
    """

    index: int
    y_mm: float
    status: str
    left: dict
    right: dict
    messages: list
    source_left: str | None = None
    source_right: str | None = None
    n_planes: int = 0
    name: str | None = None

    @property
    def number(self) -> int:
        """1-based plane number, as the messages and the wizard's list show it."""
        return self.index + 1

    @property
    def plane(self) -> int:
        """Deprecated alias of ``index`` (0-based)."""
        return self.index

    def label(self) -> str:
        """"plane N of M (y = +Y.YY mm)" for people (or the caller's ``plane_names``)."""
        return self.name or plane_label(self.index, self.n_planes, self.y_mm)

    def to_dict(self) -> dict:
        return {"index": self.index, "y_mm": self.y_mm, "status": self.status, "messages": list(self.messages),
                "left": self.left, "right": self.right, "source_left": self.source_left, "source_right": self.source_right}


def plane_label(index: int, n_planes: int, y_mm: float) -> str:
    """The one way planes are named for people: 1-based "plane N of M (y = +Y.YY mm)" (``index`` 0-based)."""
    of = f" of {n_planes}" if n_planes else ""
    return f"plane {index + 1}{of} (y = {y_mm:+.2f} mm)"


@dataclass
class PresetCalibrationResult:
    """Result of ``calibrate_preset_stereo``: the lookup, per-plane reports and the validation."""

    calibration: PresetStereoCalibration
    planes: list
    validation: dict
    detections_left: list
    detections_right: list

    @property
    def refused(self) -> list[int]:
        """0-based input indices of the refused planes."""
        return [r.index for r in self.planes if r.status == "refused"]

    @property
    def used(self) -> list[int]:
        """0-based input indices of the planes in the lookup (used or partial)."""
        return [r.index for r in self.planes if r.status != "refused"]

    def summary(self) -> dict:
        """JSON summary; planes are identified by their 0-based input ``index`` (+ y and files)."""
        def brief(r: PlaneReport) -> dict:
            return {"index": r.index, "y_mm": r.y_mm, "left": r.source_left, "right": r.source_right,
                    "why": list(r.messages)}

        return {
            "planes_total": len(self.planes),
            "planes_used": sum(r.status != "refused" for r in self.planes),
            "planes_partial": [brief(r) for r in self.planes if r.status == "partial"],
            "planes_refused": [brief(r) for r in self.planes if r.status == "refused"],
            "validation": self.validation,
        }


#: Plane rules, stated once (docs/preset-stereo.md repeats them).
PLANE_RULES = (
    "A plane is REFUSED (left out of the lookup) when, in either image: the red origin is missing or "
    "ambiguous; fewer than 12 dots could be indexed; more than 5 % of the indexed dots do not fit a "
    "regular grid; indices fall outside the printed grid; less than 25 % of the visible grid was found; "
    "or its dots jump by more than 0.3 cell against the neighbouring planes (indexed off by whole cells). "
    "A plane with 25-90 % of the visible grid is PARTIAL and used where it has dots. The calibration is "
    "refused when fewer than 2 planes are usable or more than 2 consecutive planes are refused "
    "(strict: when any plane is refused)."
)


def calibrate_preset_stereo(
    left_images: Sequence[np.ndarray],
    right_images: Sequence[np.ndarray],
    planes_y_mm: Sequence[float],
    target: Any = None,
    params: Any = None,
    strict: bool = False,
    sources_left: Sequence[str] | None = None,
    sources_right: Sequence[str] | None = None,
    camera_ids: dict | None = None,
    validate: bool = True,
    progress: Progress | None = None,
    plane_names: Sequence[str] | None = None,
) -> PresetCalibrationResult:
    """Detect, index and check the dots of every plane pair and build the lookup.

    Args:
        left_images, right_images: the synchronised pairs, one per plane (BGR arrays).
        planes_y_mm: stage position of each pair (mm), same order.
        target: ``DotMatrixTarget`` (default: the standard 1 mm target).
        params: ``core.calib.dots.DotParams``.
        strict: refuse the calibration when any plane is refused.
        sources_*: file names for the messages and the provenance.
        validate: run the leave-one-plane-out validation (stored in ``meta["validation"]``).
        plane_names: how the messages name each plane; default "plane N of M (y = ... mm)" with
            N = 1-based input position (the wizard passes its own numbers when only some planes
            were captured). JSON reports identify planes by the 0-based input ``index``.
    Raises:
        InputError: unequal counts, sizes; CalibrationError: by the plane rules (``PLANE_RULES``).
    """
    from calibration_targets.dot_matrix import default_target
    from core.calib.dots import DotParams, check_plane_sequence, detect_plane

    target = target or default_target()
    params = params or DotParams()
    nl, nr, ny = len(left_images), len(right_images), len(planes_y_mm)
    if nl != nr:
        raise InputError(f"{nl} left images but {nr} right images: every plane needs one synchronised pair "
                         "(images are paired in name order). Re-take or remove the unpaired images.")
    if ny != nl:
        raise InputError(f"{nl} image pairs but {ny} stage positions; give one stage position per pair.")
    if nl < 2:
        raise CalibrationError(f"Only {nl} plane(s) given; the preset stereo calibration needs at least 2 (41 recommended).")
    src_l = list(sources_left) if sources_left else ["left image"] * nl
    src_r = list(sources_right) if sources_right else ["right image"] * nl
    ys = [float(y) for y in planes_y_mm]
    names = list(plane_names) if plane_names is not None else [plane_label(i, nl, ys[i]) for i in range(nl)]
    if len(names) != nl:
        raise InputError(f"{len(names)} plane names for {nl} planes.")
    size = None
    for imgs, srcs in ((left_images, src_l), (right_images, src_r)):
        for i, (img, s) in enumerate(zip(imgs, srcs)):
            h, w = np.asarray(img).shape[:2]
            if size is None:
                size = (w, h)
            elif (w, h) != size:
                raise InputError(f"{names[i]}, {s} is {w}x{h} px but the first image is {size[0]}x{size[1]} px; "
                                 "all images must come from the same cameras at the same resolution.")
    det_l, det_r, reports = [], [], []
    for i in range(nl):
        name = names[i]
        report(progress, 0.8 * i / nl, f"{name}: detecting dots")
        dl = detect_plane(left_images[i], target, params, what=f"{name}, {src_l[i]}")
        dr = detect_plane(right_images[i], target, params, what=f"{name}, {src_r[i]}")
        det_l.append(dl)
        det_r.append(dr)
        status = "refused" if not (dl.usable and dr.usable) else ("partial" if "partial" in dl.flags + dr.flags else "used")
        reports.append(PlaneReport(i, ys[i], status, dl.summary(), dr.summary(), dl.messages + dr.messages,
                                   src_l[i], src_r[i], nl, names[i]))
    report(progress, 0.82, "checking the plane sequence")
    for side, dets, srcs in (("left", det_l, src_l), ("right", det_r, src_r)):
        usable = [i for i in range(nl) if reports[i].status != "refused"]
        if len(usable) < 3:
            break
        spacing = float(np.nanmedian([dets[i].spacing_px for i in usable]))
        bad = check_plane_sequence([dets[i].plane_dots() for i in usable], [ys[i] for i in usable], spacing)
        for k, err in bad.items():
            i = usable[k]
            reports[i].status = "refused"
            reports[i].messages.append(
                f"{reports[i].label()}, {srcs[i]}: its dots are {err:.1f} px off the neighbouring planes "
                "(indexed off by whole cells: a wrong origin, or the wrong stage position); re-take this plane.")
    for r in reports:
        if r.status == "refused":
            _explain_refusal(r, det_l[r.index], det_r[r.index])
    refused = [r.index for r in reports if r.status == "refused"]
    used = [r.index for r in reports if r.status != "refused"]
    why = "; ".join(m for r in reports if r.status == "refused" for m in r.messages[:1])
    if strict and refused:
        raise CalibrationError(f"{len(refused)} plane(s) refused (strict mode): {why}")
    if len(used) < 2:
        raise CalibrationError(f"Only {len(used)} usable plane(s) of {nl}: {why}")
    run = best = 0
    for r in reports:
        run = run + 1 if r.status == "refused" else 0
        best = max(best, run)
    if best > 2:
        raise CalibrationError(f"{best} consecutive planes were refused, leaving a gap the reconstruction cannot "
                               f"bridge; re-take them: {why}")
    report(progress, 0.85, "building the lookup")
    meta = {
        "target": target.to_dict(),
        "plane_rules": PLANE_RULES,
        "planes": [r.to_dict() for r in reports],
        "refused_planes": [{"index": i, "y_mm": ys[i]} for i in refused],
        "method": {"eq1": "least-squares affine map of the 4 nearest dots (homogeneous 3x4 system, pseudo-inverse)",
                   "search": "minimum D_p1 + D_p2 over adjacent usable planes",
                   "interpolation": "vector (zero crossing of P' - P'' between the bracketing planes)"},
        "software": "weldscope",
    }
    cal = PresetStereoCalibration.from_planes(
        [ys[i] for i in used], [det_l[i].plane_dots() for i in used], [det_r[i].plane_dots() for i in used],
        target.pitch_mm, size, camera_ids, meta)
    validation: dict = {}
    if validate:
        sub = Progress(lambda f, t: report(progress, 0.88 + 0.12 * f, t)) if progress is not None else None
        validation = validate_leave_one_plane_out(cal, progress=sub)
        if "held_out" in validation:  # calibration plane -> 0-based input index
            validation["held_out_index"] = [used[p] for p in validation.pop("held_out")]
        cal.meta["validation"] = validation
    report(progress, 1.0, "done")
    return PresetCalibrationResult(cal, reports, validation, det_l, det_r)


def _explain_refusal(r: PlaneReport, det_left: Any, det_right: Any) -> None:
    """Make a refused plane's messages (and its per-image summaries) agree with the decision."""
    sequence = any("off the neighbouring planes" in m for m in r.messages)
    r.messages[:] = refusal_messages(r.messages, det_left, det_right, sequence)
    for side in (r.left, r.right):
        if isinstance(side.get("messages"), list):
            side["messages"] = refusal_messages(side["messages"], det_left, det_right, sequence)


def refusal_messages(messages: Sequence[str], det_left: Any, det_right: Any, sequence_check: bool = False) -> list[str]:
    """Messages of a REFUSED plane, reworded so that none says its dots are used.

    One image's detection may call it "partial ... (used where dots were found)" while the
    other image (or the plane-sequence check, ``sequence_check``) refused the whole plane; that
    message then says the dots are not used, and why. Other messages are unchanged.
    """
    causes = [f"the problem with the {side} image" for side, d in (("left", det_left), ("right", det_right))
              if not d.usable]
    if sequence_check:
        causes.append("the plane-sequence check")
    because = " and ".join(causes) or "another check"
    return [m.replace(" (used where dots were found).", f"; not used: the whole plane is refused because of {because}.")
            for m in messages]
