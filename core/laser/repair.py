"""Repair of lost laser-stripe data on flatbed lap welds (paper 001), with the MMO baseline.

Per profile (one laser stripe, points ordered along x):

1. **Lost segments**: runs of points without a centre-line height (z NaN, or flagged lost)
   whose stripe intensity is still measured (``usable`` False marks saturated or unmeasured
   intensity: those points can never be repaired from intensity).
2. **Cross-section model** (paper 001 Fig. 2): the two plates are straight lines fitted to the
   measured ends of the profile; A (end point) is the last measured point on the plate the bead
   starts from, B (toe) the last measured point on the other plate, C the highest measured
   point between them; the bead between A and B is an arc (circle fitted to the measured bead
   points, the toe extensions excluded), in a frame whose Y axis goes through the arc centre,
   so a surface point is P(x, theta) with theta its angle from that axis.
3. **Intensity model** (Eq. 6): L = k cos(theta) phi(z). theta is the angle between the surface
   normal and the direction to the laser; phi(z) is the sensor-geometry factor (default: the
   fan sheet's irradiance, r_laser(0) / r_laser(z), see ``phi_laser_distance``; the paper's Eq. 5
   form is ``phi_paper_eq5``). k is the median of L / (cos(theta) phi(z)) over the measured
   points: around C and B (``k_source="features"``, the paper's choice), or over all of them
   (``"all"``, the default: specular glints near C bias the paper's choice; ``bench repair``
   reports both).
4. **Step-by-step solution** for each lost point (paper's steps 1-4): the initial z is the
   model's; from the measured intensity, cos(theta) = L / (k phi(z)) gives the surface slope
   (the root on the model's side of the normal); it is fused with the model slope by their
   uncertainties (intensity carries little slope information where the surface faces the laser,
   since d cos / d theta = 0 there); starting at the measured edge of the segment, each point's
   z is its neighbour's plus the slope step. A segment bounded by measured points on both sides
   is integrated from the left edge and the misclosure at the right edge is spread linearly
   (equivalent to marching from both edges and blending).
5. **Acceptance**: a point is repaired only if its intensity is usable, it is not within
   ``toe_band_mm`` of A or B (the steep toe: paper 001 reports those cannot be repaired), its
   segment is at most ``max_gap_mm`` long and closes within ``max_misclosure_mm``, and the
   result stays within ``max_model_dev_mm`` of the model. Every other lost point stays lost.

Every point carries a status: ``MEASURED`` (0), ``REPAIRED`` (1) or ``LOST`` (2, z NaN). A
repaired point never passes for a measured one.

MMO baseline (``repair_profile_mmo``): morphological closing of the stripe's validity along the
profile with a flat element of ``element_px`` samples (it bridges gaps of at most
element_px - 1 samples, as closing the stripe image does), the bridged points interpolated
linearly between the gap ends.

Frames and units: x across the weld and z up, in the sensor's cross-section plane (the laser
sheet), mm; intensity in any linear unit (only ratios matter).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

MEASURED, REPAIRED, LOST = 0, 1, 2

#: Why a lost point was not repaired (``ProfileRepair.reason``); 0 for measured or repaired points.
WHY_NONE, WHY_NO_MODEL, WHY_INTENSITY, WHY_TOE, WHY_GAP, WHY_MISCLOSURE, WHY_MODEL_DEV, WHY_OPEN_GAP = range(8)
WHY_TEXT = {
    WHY_NONE: "", WHY_NO_MODEL: "no cross-section model", WHY_INTENSITY: "intensity saturated or not measured",
    WHY_TOE: "at the weld toe / end point", WHY_GAP: "gap too long", WHY_MISCLOSURE: "segment does not close",
    WHY_MODEL_DEV: "too far from the model", WHY_OPEN_GAP: "gap at the profile end too long",
}


@dataclass(frozen=True)
class RepairGeometry:
    """Laser and camera positions in the cross-section frame, mm (paper 001 Fig. 3: H, S_l, S_w)."""

    laser_x_mm: float = 0.0
    laser_z_mm: float = 150.0
    cam_x_mm: float = 0.0
    cam_y_mm: float = 106.0
    cam_z_mm: float = 106.0


PhiFn = Callable[[np.ndarray, np.ndarray, RepairGeometry], np.ndarray]


def phi_laser_distance(x: np.ndarray, z: np.ndarray, geo: RepairGeometry) -> np.ndarray:
    """phi(z) = r_laser(x, 0) / r_laser(x, z): a fan sheet's irradiance falls as 1 / distance."""
    dx = geo.laser_x_mm - x
    return np.sqrt(dx * dx + geo.laser_z_mm**2) / np.sqrt(dx * dx + (geo.laser_z_mm - z) ** 2)


def phi_paper_eq5(x: np.ndarray, z: np.ndarray, geo: RepairGeometry) -> np.ndarray:
    """phi(z) of paper 001 Eq. 5 with a Lambertian BRDF: proportional to sqrt((H - z)^2 + S_l^2 + S_w^2),
    normalised to 1 at z = 0."""
    s2 = (geo.cam_x_mm - x) ** 2 + geo.cam_y_mm**2
    return np.sqrt((geo.cam_z_mm - z) ** 2 + s2) / np.sqrt(geo.cam_z_mm**2 + s2)


@dataclass(frozen=True)
class RepairParams:
    plate_fraction: float = 0.2       #: share of the profile at each end used to fit the plates
    plate_tol_mm: float = 0.12        #: a point within this of a plate line is on the plate
    toe_band_mm: float = 0.25         #: lost points this close to A or B are not repaired
    arc_exclude_mm: float = 0.5       #: bead points this close to A/B are left out of the arc fit
    k_source: str = "all"             #: "all" measured points (default) or "features" (C and B, the paper's)
    k_window_mm: float = 0.4          #: neighbourhood of C and B used for k
    intensity_sigma: float = 0.04     #: relative uncertainty of a measured intensity
    model_slope_sigma: float = 0.25   #: uncertainty of the model's slope
    smooth_px: int = 5                #: moving mean of the intensity inside a lost segment
    max_gap_mm: float = 8.0
    max_misclosure_mm: float = 0.6
    max_model_dev_mm: float = 0.8
    max_open_gap_mm: float = 5.0      #: a run solved from one measured edge may be this long
    widen_toe_zone: bool = False
    max_plate_slope: float = 0.15     #: a plate line steeper than this is not a plate (bead points in it)      #: the toe zone reaches the measured plate when the toe is in a gap


@dataclass
class LapWeldModel:
    """Cross-section model: plates z = a + b x left and right, and the bead arc between them.

    The model surface is max(arc, plate) on each side of the arc centre, so the toe B and the end
    point A are where the arc meets the plates. ``xa``/``xb`` are those model feature points (the
    measured extents where the arc does not reach a plate line); ``c`` is the arc apex C.
    """

    left: tuple[float, float]
    right: tuple[float, float]
    upper_side: str                  #: "left" or "right": the plate the bead starts from (A)
    xa: float
    xb: float
    c: tuple[float, float]
    arc: tuple[float, float, float]  #: (x centre, z centre, radius)
    k: float = float("nan")
    xa_meas: float = float("nan")    #: last measured point on the plate at A's side
    xb_meas: float = float("nan")    #: last measured point on the plate at B's side

    def toe_zone(self, x: np.ndarray, band_mm: float, widen: bool = True) -> np.ndarray:
        """Points near A or B: within ``band_mm`` of the model point, and all the way to the measured
        plate when the two disagree (the toe lies in a gap, its position is uncertain)."""
        zone = np.zeros(np.shape(x), bool)
        for xm, xs in ((self.xa, self.xa_meas), (self.xb, self.xb_meas)):
            lo, hi = (min(xm, xs), max(xm, xs)) if (widen and np.isfinite(xs)) else (xm, xm)
            zone |= (x > lo - band_mm) & (x < hi + band_mm)
        return zone

    @property
    def x_left_end(self) -> float:
        return min(self.xa, self.xb)

    @property
    def x_right_end(self) -> float:
        return max(self.xa, self.xb)

    def z_and_slope(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Model height and slope dz/dx at x."""
        x = np.asarray(x, np.float64)
        xc, zc, r = self.arc
        u = x - xc
        inside = r * r - u * u
        with np.errstate(invalid="ignore", divide="ignore"):
            root = np.sqrt(np.where(inside > 1e-12, inside, np.nan))
            za = np.where(np.isfinite(root), zc + root, -np.inf)
            sa = -u / root
        a, b = np.where(x < xc, self.left[0], self.right[0]), np.where(x < xc, self.left[1], self.right[1])
        zp = a + b * x
        on_arc = za > zp
        return np.where(on_arc, za, zp), np.where(on_arc, sa, b)

    def theta(self, x: np.ndarray) -> np.ndarray:
        """Angle (rad) of P(x) on the arc from the weld frame's Y axis (the vertical through the arc centre)."""
        xc, _, r = self.arc
        return np.arcsin(np.clip((np.asarray(x) - xc) / r, -1, 1))


def _circle_line(arc: tuple[float, float, float], line: tuple[float, float]) -> tuple[float, float] | None:
    """x of the two intersections of the circle and the line z = a + b x (sorted), or None."""
    xc, zc, r = arc
    a, b = line
    # (x - xc)^2 + (a + b x - zc)^2 = r^2
    A = 1 + b * b
    B = 2 * (-xc + b * (a - zc))
    C = xc * xc + (a - zc) ** 2 - r * r
    d = B * B - 4 * A * C
    if d <= 0:
        return None
    q = np.sqrt(d)
    return float((-B - q) / (2 * A)), float((-B + q) / (2 * A))


@dataclass
class ProfileRepair:
    z_mm: np.ndarray                 #: (N,) measured or repaired heights, NaN where still lost
    status: np.ndarray               #: (N,) int8 MEASURED / REPAIRED / LOST
    model: LapWeldModel | None = None
    message: str = ""
    reason: np.ndarray | None = None  #: (N,) int8 WHY_* code of each point still lost
    model_borrowed: bool = False      #: the model came from a neighbouring profile

    @property
    def n_lost(self) -> int:
        return int(np.count_nonzero(self.status != MEASURED))

    @property
    def n_repaired(self) -> int:
        return int(np.count_nonzero(self.status == REPAIRED))


def lost_segments(lost: np.ndarray) -> list[tuple[int, int]]:
    """Runs of True in ``lost`` as (start, stop) index pairs, stop exclusive."""
    lost = np.asarray(lost, bool)
    if not lost.any():
        return []
    d = np.diff(np.concatenate(([0], lost.view(np.int8), [0])))
    starts = np.flatnonzero(d == 1)
    stops = np.flatnonzero(d == -1)
    return list(zip(starts.tolist(), stops.tolist()))


def _line_fit(x: np.ndarray, z: np.ndarray) -> tuple[float, float] | None:
    """Robust straight line z = a + b x (least squares, one pass of outlier rejection)."""
    if x.size < 3:
        return None
    a = b = 0.0
    for _ in range(2):
        xm, zm = x.mean(), z.mean()
        dx = x - xm
        sxx = float(dx @ dx)
        b = float(dx @ (z - zm)) / sxx if sxx > 0 else 0.0
        a = float(zm - b * xm)
        res = z - (a + b * x)
        mad = float(np.median(np.abs(res))) * 1.4826 + 1e-6
        keep = np.abs(res) < 4 * mad
        nk = int(np.count_nonzero(keep))
        if nk == x.size or nk < 3:
            break
        x, z = x[keep], z[keep]
    return a, b


def _circle_fit(x: np.ndarray, z: np.ndarray) -> tuple[float, float, float] | None:
    """Algebraic (Kasa) circle fit: x^2 + z^2 + D x + E z + F = 0."""
    if x.size < 5:
        return None
    A = np.column_stack([x, z, np.ones_like(x)])
    b = -(x * x + z * z)
    try:
        (D, E, F), *_ = np.linalg.lstsq(A, b, rcond=None)
    except np.linalg.LinAlgError:
        return None
    xc, zc = -D / 2, -E / 2
    r2 = xc * xc + zc * zc - F
    if not np.isfinite(r2) or r2 <= 0:
        return None
    return float(xc), float(zc), float(np.sqrt(r2))


def fit_lap_weld_model(x: np.ndarray, z: np.ndarray, params: RepairParams = RepairParams()) -> LapWeldModel | None:
    """Plates, feature points A, B, C and the bead arc from the measured points (z finite) of a profile."""
    ok = np.isfinite(z)
    if np.count_nonzero(ok) < 20:
        return None
    xm, zm = x[ok], z[ok]
    span = x[-1] - x[0]
    nl = xm < x[0] + params.plate_fraction * span
    nr = xm > x[-1] - params.plate_fraction * span
    if np.count_nonzero(nl) < 10 or np.count_nonzero(nr) < 10:
        return None                    # a plate is not measured: no model
    left = _line_fit(xm[nl], zm[nl])
    right = _line_fit(xm[nr], zm[nr])
    if left is None or right is None or abs(left[1]) > params.max_plate_slope or abs(right[1]) > params.max_plate_slope:
        return None
    on_left = np.abs(zm - (left[0] + left[1] * xm)) < params.plate_tol_mm
    on_right = np.abs(zm - (right[0] + right[1] * xm)) < params.plate_tol_mm
    # walk in from each end while the points stay on the plate
    off_l = np.flatnonzero(~on_left)
    off_r = np.flatnonzero(~on_right)
    if off_l.size == 0 or off_r.size == 0:
        return None
    il = max(off_l[0] - 1, 0)        # last point on the left plate
    ir = min(off_r[-1] + 1, xm.size - 1)  # first point on the right plate
    if ir - il < 6:
        return None
    x_left_end, x_right_end = float(xm[il]), float(xm[ir])
    bead = slice(il + 1, ir)
    xb_, zb_ = xm[bead], zm[bead]
    ic = int(np.argmax(zb_))
    c = (float(xb_[ic]), float(zb_[ic]))
    sel = (xb_ > x_left_end + params.arc_exclude_mm) & (xb_ < x_right_end - params.arc_exclude_mm)
    if np.count_nonzero(sel) < 6:
        sel = np.ones(xb_.size, bool)
    arc = _circle_fit(xb_[sel], zb_[sel])
    if arc is None or arc[2] > 50 * max(span, 1.0):
        return None
    upper_left = left[0] + left[1] * x_left_end >= right[0] + right[1] * x_right_end
    upper_side = "left" if upper_left else "right"
    # model feature points: where the arc meets the plates (else the measured extents)
    hit_l = _circle_line(arc, left)
    hit_r = _circle_line(arc, right)
    xl = hit_l[0] if hit_l is not None and hit_l[0] < arc[0] else x_left_end
    xr = hit_r[1] if hit_r is not None and hit_r[1] > arc[0] else x_right_end
    xa, xb = (xl, xr) if upper_left else (xr, xl)
    xam, xbm = (x_left_end, x_right_end) if upper_left else (x_right_end, x_left_end)
    c = (arc[0], arc[1] + arc[2])
    return LapWeldModel(left=left, right=right, upper_side=upper_side, xa=xa, xb=xb, c=c, arc=arc,
                        xa_meas=xam, xb_meas=xbm)


def _fits(model: LapWeldModel, x: np.ndarray, z: np.ndarray, params: RepairParams) -> bool:
    """True when ``model`` describes the measured points of this profile (median residual within plate_tol)."""
    ok = np.isfinite(z)
    if np.count_nonzero(ok) < 10:
        return False
    zm, _ = model.z_and_slope(x[ok])
    return bool(np.median(np.abs(z[ok] - zm)) < params.plate_tol_mm)


def _cos_incidence(x: np.ndarray, z: np.ndarray, s: np.ndarray, geo: RepairGeometry) -> np.ndarray:
    """cos(theta) between the normal of slope s (in the sheet) and the direction to the laser."""
    wx = geo.laser_x_mm - x
    wz = geo.laser_z_mm - z
    r = np.sqrt(wx * wx + wz * wz)
    return (-s * wx + wz) / (r * np.sqrt(1 + s * s))


def _slope_from_cos(c: np.ndarray, x: np.ndarray, z: np.ndarray, s_model: np.ndarray, geo: RepairGeometry,
                    sigma_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slope solving cos_i(s) = c on the model's side, and its 1-sigma uncertainty from sigma_c."""
    wx = geo.laser_x_mm - x
    wz = geo.laser_z_mm - z
    r = np.sqrt(wx * wx + wz * wz)
    wx, wz = wx / r, wz / r
    s_face = -wx / wz                      # slope whose normal points at the laser (cos = 1)
    cc = np.clip(c, 1e-3, 1.0)
    disc = np.sqrt(np.clip(1.0 - cc * cc, 0.0, None))
    den = wx * wx - cc * cc
    den = np.where(np.abs(den) < 1e-9, -1e-9, den)
    s1 = (wx * wz + cc * disc) / den
    s2 = (wx * wz - cc * disc) / den
    # the two roots lie on either side of s_face; take the one on the model's side
    pick1 = np.sign(s1 - s_face) == np.sign(s_model - s_face)
    s = np.where(pick1, s1, s2)
    # d cos / d s by a small central difference, for the uncertainty
    h = 1e-4
    dc = (_cos_incidence(x, z, s + h, geo) - _cos_incidence(x, z, s - h, geo)) / (2 * h)
    sig = sigma_c / np.maximum(np.abs(dc), 1e-6)
    # near the slope facing the laser cos is flat (dc/ds -> 0) and the first-order sigma diverges;
    # there the second order bounds it: cos falls by sigma_c at a slope offset of sqrt(2 sigma_c)
    bound = np.sqrt(2.0 * sigma_c) * (1.0 + s * s)
    sig = np.minimum(sig, bound)
    s = np.where(c >= 1.0, s_face, s)
    return s, sig


def _local_slope(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Central-difference slope of measured points whose both neighbours are measured (else NaN)."""
    s = np.full(x.shape, np.nan)
    s[1:-1] = (z[2:] - z[:-2]) / (x[2:] - x[:-2])
    return s


def estimate_k(x: np.ndarray, z: np.ndarray, intensity: np.ndarray, usable: np.ndarray, model: LapWeldModel,
               geo: RepairGeometry, phi: PhiFn, params: RepairParams) -> float:
    """k of Eq. 6 = L / (cos(theta) phi(z)), median over measured points near C and B (or all)."""
    s = _local_slope(x, z)
    ok = np.isfinite(z) & np.isfinite(s) & usable & np.isfinite(intensity) & (intensity > 0)
    if params.k_source == "features":
        w = params.k_window_mm
        near_c = np.abs(x - model.c[0]) <= w
        # B neighbourhood: on the bead side of the toe, clear of the toe extension
        side = np.sign(model.c[0] - model.xb)
        db = (x - model.xb) * side
        near_b = (db >= params.toe_band_mm) & (db <= params.toe_band_mm + 2 * w)
        sel = ok & (near_c | near_b)
        if np.count_nonzero(sel) < 3:
            sel = ok
    elif params.k_source == "all":
        sel = ok
    else:
        raise ValueError(f"k_source must be 'features' or 'all', not {params.k_source!r}")
    if not sel.any():
        return float("nan")
    cos_i = _cos_incidence(x[sel], z[sel], s[sel], geo)
    kk = intensity[sel] / (np.maximum(cos_i, 1e-3) * phi(x[sel], z[sel], geo))
    return float(np.median(kk))


def _moving_mean(v: np.ndarray, ok: np.ndarray, n: int) -> np.ndarray:
    """Mean of the ``ok`` values of v in a window of n samples (NaN where the window has none)."""
    if n <= 1:
        return np.where(ok, v, np.nan)
    ker = np.ones(n)
    num = np.convolve(np.where(ok, v, 0.0), ker, mode="same")
    den = np.convolve(ok.astype(np.float64), ker, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / den, np.nan)


def repair_profile(
    x_mm: np.ndarray,
    z_mm: np.ndarray,
    intensity: np.ndarray,
    lost: np.ndarray | None = None,
    usable: np.ndarray | None = None,
    geometry: RepairGeometry = RepairGeometry(),
    params: RepairParams = RepairParams(),
    phi: PhiFn = phi_laser_distance,
    model: LapWeldModel | None = None,
) -> ProfileRepair:
    """Repair the lost points of one profile by the intensity model (paper 001).

    Args:
        x_mm: (N,) increasing stripe positions across the weld.
        z_mm: (N,) heights, NaN where the stripe was lost.
        intensity: (N,) stripe intensity per unit length (also at lost points).
        lost: (N,) bool, default ``~isfinite(z_mm)``; lost points' z is ignored.
        usable: (N,) bool, intensity usable (False for saturated / unmeasured), default finite & > 0.
        model: a cross-section model to use when this profile's own fit fails (``repair_scan``
            passes a neighbouring profile's; it is used only if it fits this profile's measured points).
    """
    x = np.asarray(x_mm, np.float64)
    z = np.asarray(z_mm, np.float64).copy()
    L = np.asarray(intensity, np.float64)
    lost = ~np.isfinite(z) if lost is None else np.asarray(lost, bool) | ~np.isfinite(z)
    z[lost] = np.nan
    if usable is None:
        usable = np.isfinite(L) & (L > 0)
    else:
        usable = np.asarray(usable, bool) & np.isfinite(L) & (L > 0)
    status = np.where(lost, LOST, MEASURED).astype(np.int8)
    reason = np.where(lost, WHY_NO_MODEL, WHY_NONE).astype(np.int8)
    if not lost.any():
        return ProfileRepair(z, status, None, "nothing lost", reason)
    own = fit_lap_weld_model(x, z, params)
    borrowed = False
    if own is None and model is not None and _fits(model, x, z, params):
        own, borrowed = dataclasses.replace(model), True
    model = own
    if model is None:
        return ProfileRepair(z, status, None, "cross-section model could not be fitted (too few measured bead or plate points)",
                             reason)
    model.k = estimate_k(x, z, L, usable, model, geometry, phi, params)
    if not (np.isfinite(model.k) and model.k > 0):
        return ProfileRepair(z, status, model, "intensity coefficient k could not be estimated", reason)
    zm, sm = model.z_and_slope(x)
    Ls = _moving_mean(L, usable & lost, params.smooth_px)
    segs = lost_segments(lost)
    n = x.size
    near_toe = model.toe_zone(x, params.toe_band_mm, params.widen_toe_zone)
    on_plate = (x < model.x_left_end - params.toe_band_mm) | (x > model.x_right_end + params.toe_band_mm)
    out = z.copy()
    # the slope of every lost point at once (the model z serves as the initial z: step 1)
    idx = np.flatnonzero(lost)
    zi = np.where(np.isfinite(zm[idx]), zm[idx], np.nan)
    c = Ls[idx] / (model.k * phi(x[idx], np.nan_to_num(zi), geometry))
    # intensity noise: the nominal relative sigma, or what the segment's own scatter shows (the
    # stripe under ambient light is measured over a bright background and is noisier)
    # (per segment: mean |difference| of consecutive usable intensities, E|d| = 2 sigma / sqrt(pi))
    rel_noise = np.full(n, params.intensity_sigma)
    seg_id = np.cumsum(np.concatenate(([0], (np.diff(lost.view(np.int8)) == 1).astype(np.int64))))
    pair = lost[1:] & lost[:-1] & usable[1:] & usable[:-1]
    if pair.any():
        sid = seg_id[1:][pair]
        dl = np.abs(np.diff(L))[pair]
        cnt = np.bincount(sid)
        mean_d = np.bincount(sid, dl) / np.maximum(cnt, 1)
        est = np.where(cnt >= 5, mean_d * np.sqrt(np.pi) / 2 / model.k, 0.0)
        per_pt = est[np.minimum(seg_id, est.size - 1)]
        rel_noise = np.where(lost, np.maximum(params.intensity_sigma, per_pt), rel_noise)
    sig_c = rel_noise[idx] * np.maximum(c, 1e-3) / np.sqrt(max(params.smooth_px, 1))
    s_int, sig_int = _slope_from_cos(c, x[idx], np.nan_to_num(zi), np.nan_to_num(sm[idx]), geometry, sig_c)
    w_i = np.where(np.isfinite(s_int) & np.isfinite(c), 1.0 / np.maximum(sig_int, 1e-6) ** 2, 0.0)
    # the model's slope is uncertain by an angle, i.e. by (1 + s^2) in slope
    smi = np.nan_to_num(sm[idx])
    w_m = 1.0 / (params.model_slope_sigma * (1 + smi * smi)) ** 2
    s_fused = np.full(n, np.nan)
    s_fused[idx] = (np.nan_to_num(s_int) * w_i + smi * w_m) / (w_i + w_m)
    closed: list[tuple[int, int]] = []
    for a, b in segs:
        seg = slice(a, b)
        length = x[min(b, n - 1)] - x[max(a - 1, 0)]
        if (a == 0 and b == n) or length > params.max_gap_mm:
            reason[seg] = WHY_GAP
            continue
        # the toe zones split a segment: each part is solved from the measured edge it touches
        blocked = near_toe[seg]
        if not blocked.any():
            if a > 0 and b < n:
                closed.append((a, b))   # bounded on both sides: solved together below
            else:
                _solve_run(x, z, a, b, a, b, s_fused, sm, zm, usable, params, out, status, reason, on_plate)
            continue
        reason[seg] = np.where(blocked, WHY_TOE, reason[seg])
        for ra, rb in lost_segments(~blocked):
            ra, rb = ra + a, rb + a
            _solve_run(x, z, ra, rb, a, b, s_fused, sm, zm, usable, params, out, status, reason, on_plate)
    if closed:
        _solve_closed_runs(x, z, np.array(closed), s_fused, sm, zm, usable, params, out, status, reason)
    return ProfileRepair(out, status, model, "", reason, borrowed)


def _solve_closed_runs(x: np.ndarray, z: np.ndarray, runs: np.ndarray, s_fused: np.ndarray, sm: np.ndarray,
                       zm: np.ndarray, usable: np.ndarray, params: RepairParams, out: np.ndarray, status: np.ndarray,
                       reason: np.ndarray) -> None:
    """All runs measured on both sides at once: the same integration and linear closure as
    ``_solve_run``, vectorised over the runs (one cumulative sum over the profile)."""
    n = x.size
    ra, rb = runs[:, 0], runs[:, 1]
    lens = rb - ra
    # slopes of the measured data at the edges (two points away from the gap), else the model's
    i0, i2 = ra - 1, ra - 3
    j2 = rb + 2
    with np.errstate(invalid="ignore", divide="ignore"):
        sl = np.where(i2 >= 0, (z[i0] - z[np.maximum(i2, 0)]) / (x[i0] - x[np.maximum(i2, 0)]), np.nan)
        sr = np.where(j2 < n, (z[np.minimum(j2, n - 1)] - z[rb]) / (x[np.minimum(j2, n - 1)] - x[rb]), np.nan)
    sl = np.where(np.isfinite(sl), sl, np.nan_to_num(sm[i0]))
    sr = np.where(np.isfinite(sr), sr, np.nan_to_num(sm[rb]))
    # fall back to the model when a point two away is itself lost
    sl = np.where(np.isfinite(z[np.maximum(ra - 2, 0)]) & np.isfinite(z[np.maximum(i2, 0)]), sl, np.nan_to_num(sm[i0]))
    sr = np.where(np.isfinite(z[np.minimum(rb + 1, n - 1)]) & np.isfinite(z[np.minimum(j2, n - 1)]), sr,
                  np.nan_to_num(sm[rb]))
    member = np.repeat(np.arange(len(runs)), lens)
    idx = np.concatenate([np.arange(a, b) for a, b in runs]) if len(runs) > 1 else np.arange(ra[0], rb[0])
    first = np.zeros(idx.size, bool)
    first[np.concatenate(([0], np.cumsum(lens)[:-1]))] = True
    s_here = s_fused[idx]
    s_prev = np.where(first, sl[member], s_fused[np.maximum(idx - 1, 0)])
    inc = 0.5 * (s_prev + s_here) * (x[idx] - x[idx - 1])
    csum = np.cumsum(inc)
    before = np.concatenate(([0.0], csum))[np.concatenate(([0], np.cumsum(lens)[:-1]))][member]
    zc = z[ra - 1][member] + csum - before
    last = np.cumsum(lens) - 1
    close = 0.5 * (s_fused[rb - 1] + sr) * (x[rb] - x[rb - 1])
    mis = zc[last] + close - z[rb]
    frac = (x[idx] - x[ra - 1][member]) / (x[rb] - x[ra - 1])[member]
    zs = zc - mis[member] * frac
    bad_run = (np.abs(mis) > params.max_misclosure_mm) | ~np.isfinite(mis)
    finite = np.isfinite(zs)
    dev_ok = np.isfinite(zm[idx]) & (np.abs(zs - zm[idx]) <= params.max_model_dev_mm)
    ok = usable[idx] & dev_ok & ~bad_run[member] & finite
    out[idx] = np.where(ok, zs, np.nan)
    status[idx] = np.where(ok, REPAIRED, LOST)
    reason[idx] = np.where(ok, WHY_NONE, np.where(bad_run[member], WHY_MISCLOSURE,
                                                   np.where(~finite, WHY_NO_MODEL,
                                                            np.where(~usable[idx], WHY_INTENSITY, WHY_MODEL_DEV))))


def _solve_run(x: np.ndarray, z: np.ndarray, ra: int, rb: int, a: int, b: int, s_fused: np.ndarray, sm: np.ndarray,
               zm: np.ndarray, usable: np.ndarray, params: RepairParams, out: np.ndarray, status: np.ndarray,
               reason: np.ndarray, on_plate: np.ndarray) -> None:
    """Integrate the fused slopes over the lost run [ra, rb) of the segment [a, b) from its measured edge(s)."""
    n = x.size
    run = slice(ra, rb)
    has_l = ra == a and a > 0
    has_r = rb == b and b < n
    if not (has_l or has_r):
        reason[run] = WHY_TOE           # between toe zones, no measured edge to start from
        return
    s_run = s_fused[run]
    if not np.isfinite(s_run).all():
        reason[run] = WHY_NO_MODEL
        return
    if has_l and has_r:
        # both edges measured: integrate from the left edge, spread the misclosure at the right
        # edge linearly (the same as marching from both edges and blending)
        s_prev = _edge_slope(x, z, ra - 1, +1, sm)
        s_next = _edge_slope(x, z, rb, -1, sm)
        sl = np.concatenate(([s_prev], s_run, [s_next]))
        dz = 0.5 * (sl[1:] + sl[:-1]) * np.diff(x[ra - 1:rb + 1])
        zc = z[ra - 1] + np.cumsum(dz)
        mis = zc[-1] - z[rb]
        if abs(mis) > params.max_misclosure_mm:
            reason[run] = WHY_MISCLOSURE
            return
        zs = zc[:-1] - mis * (x[run] - x[ra - 1]) / (x[rb] - x[ra - 1])
    else:
        # a run solved from one edge drifts with its length; on a plate (a straight line fitted to
        # many points) it does not, so only the part of the run off the plates counts
        off_plate = np.count_nonzero(~on_plate[run]) * (x[-1] - x[0]) / max(n - 1, 1)
        if off_plate > params.max_open_gap_mm:
            reason[run] = WHY_OPEN_GAP
            return
        if has_l:
            s_prev = _edge_slope(x, z, ra - 1, +1, sm)
            sl = np.concatenate(([s_prev], s_run))
            zs = z[ra - 1] + np.cumsum(0.5 * (sl[1:] + sl[:-1]) * np.diff(x[ra - 1:rb]))
        else:
            s_next = _edge_slope(x, z, rb, -1, sm)
            sr = np.concatenate((s_run, [s_next]))
            zs = z[rb] - np.cumsum((0.5 * (sr[1:] + sr[:-1]) * np.diff(x[ra:rb + 1]))[::-1])[::-1]
    dev_ok = np.isfinite(zm[run]) & (np.abs(zs - zm[run]) <= params.max_model_dev_mm)
    ok = usable[run] & dev_ok
    out[run] = np.where(ok, zs, np.nan)
    status[run] = np.where(ok, REPAIRED, LOST)
    reason[run] = np.where(ok, WHY_NONE, np.where(~usable[run], WHY_INTENSITY, WHY_MODEL_DEV))


def _edge_slope(x: np.ndarray, z: np.ndarray, i: int, direction: int, sm: np.ndarray) -> float:
    """Slope of the measured data at the segment edge i (looking away from the gap), else the model's."""
    j = i - direction
    k = i - 2 * direction
    if 0 <= k < x.size and np.isfinite(z[j]) and np.isfinite(z[k]):
        return float((z[i] - z[k]) / (x[i] - x[k]))
    return float(sm[i]) if np.isfinite(sm[i]) else 0.0


def repair_profile_mmo(x_mm: np.ndarray, z_mm: np.ndarray, lost: np.ndarray | None = None,
                       element_px: int = 7) -> ProfileRepair:
    """MMO baseline: closing of the validity with a flat element of ``element_px`` samples,
    bridged gaps interpolated linearly (gaps longer than element_px - 1 stay lost)."""
    x = np.asarray(x_mm, np.float64)
    z = np.asarray(z_mm, np.float64).copy()
    lost = ~np.isfinite(z) if lost is None else np.asarray(lost, bool) | ~np.isfinite(z)
    z[lost] = np.nan
    status = np.where(lost, LOST, MEASURED).astype(np.int8)
    n = x.size
    for a, b in lost_segments(lost):
        if a == 0 or b == n or (b - a) > element_px - 1:
            continue
        t = (x[a:b] - x[a - 1]) / (x[b] - x[a - 1])
        z[a:b] = z[a - 1] + t * (z[b] - z[a - 1])
        status[a:b] = REPAIRED
    reason = np.where(status == LOST, WHY_GAP, WHY_NONE).astype(np.int8)
    return ProfileRepair(z, status, None, "", reason)


@dataclass
class ScanRepair:
    """Repair of many profiles (rows)."""

    z_mm: np.ndarray        #: (P, N)
    status: np.ndarray      #: (P, N) int8
    models: list = field(default_factory=list)
    reason: np.ndarray | None = None  #: (P, N) int8 WHY_* codes

    @property
    def n_lost(self) -> int:
        return int(np.count_nonzero(self.status != MEASURED))

    @property
    def n_repaired(self) -> int:
        return int(np.count_nonzero(self.status == REPAIRED))

    @property
    def proportion(self) -> float:
        """Repaired / lost (paper 001 Table 1's "proportion of repairs")."""
        return self.n_repaired / self.n_lost if self.n_lost else 1.0


def repair_scan(x_mm: np.ndarray, z_mm: np.ndarray, intensity: np.ndarray | None = None,
                usable: np.ndarray | None = None, method: str = "model",
                geometry: RepairGeometry = RepairGeometry(), params: RepairParams = RepairParams(),
                phi: PhiFn = phi_laser_distance, element_px: int = 7, borrow_profiles: int = 20,
                progress=None) -> ScanRepair:
    """Repair every profile (row) of ``z_mm`` (P, N) sampled at ``x_mm`` (N,) with ``method`` "model" or "mmo".

    Model repair: a profile whose own cross-section model cannot be fitted (too much of it lost)
    may use the model of the last profile, at most ``borrow_profiles`` rows back, whose own fit
    succeeded, if that model fits its measured points (the weld changes slowly along its length).
    """
    from core.progress import report

    Z = np.atleast_2d(np.asarray(z_mm, np.float64))
    P = Z.shape[0]
    outz = np.empty_like(Z)
    outs = np.empty(Z.shape, np.int8)
    outr = np.empty(Z.shape, np.int8)
    models = []
    last_model, last_p = None, -10**9
    for p in range(P):
        if progress is not None and p % 50 == 0:
            report(progress, p / P, f"repairing profile {p + 1} of {P}")
        if method == "model":
            if intensity is None:
                raise ValueError("the model repair needs the stripe intensity")
            borrow = last_model if p - last_p <= borrow_profiles else None
            r = repair_profile(x_mm, Z[p], np.atleast_2d(intensity)[p],
                               usable=None if usable is None else np.atleast_2d(usable)[p],
                               geometry=geometry, params=params, phi=phi, model=borrow)
            if r.model is not None and not r.model_borrowed:
                last_model, last_p = r.model, p
        elif method == "mmo":
            r = repair_profile_mmo(x_mm, Z[p], element_px=element_px)
        else:
            raise ValueError(f"method must be 'model' or 'mmo', not {method!r}")
        outz[p], outs[p], outr[p] = r.z_mm, r.status, r.reason
        models.append(r.model)
    return ScanRepair(outz, outs, models, outr)
