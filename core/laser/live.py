"""Live laser profiling: one camera image -> the measured profile of every column + scan points.

``LiveProfiler`` chains the existing laser functions for a live source, one frame at a time:

    image --extract_stripe--> (u, v) per column --reconstruct_profile--> sensor-frame profile (mm)
          --ScanAssembler.place--> scan points (travel frame by encoder, or robot base by pose)

and returns a ``LiveProfile`` holding, **per image column** (index = column u, length W):

- ``x_mm``, ``z_mm``: the profile point in the sensor frame (``core.laser.profile.sensor_frame``:
  x along the line, z up towards the camera side), mm. ``z_mm`` is NaN where the column is lost;
  ``x_mm`` is also given for lost columns inside the stripe's extent (the ray of the column at
  the row interpolated from its measured neighbours meets the plane there), NaN outside it.
- ``intensity``: the stripe's raw peak (DN) from the detector; for a lost column inside the extent
  the raw peak of the image within +-2 rows of the interpolated row (the input of the
  intensity-based repair of paper 001, ``core.laser.repair``); NaN where nothing was sampled.
- ``flags``: the stripe flags (``FLAG_SATURATED`` 1, ``FLAG_WEAK`` 2, ``FLAG_DOUBLED`` 4) and
  ``FLAG_LOST`` (8): no usable centre in this column (no stripe point, or a flag in
  ``lost_flags``, by default doubled: with a reflection the true line cannot be told).

Nothing here is new geometry: the maths is ``core.laser.stripe``, ``core.laser.profile`` and
``core.laser.scan``. ``nominal_calibration_for(scene)`` gives the simulator rig's exact camera and
light plane for the simulated laser scenes (``source == "simulator nominal"``), for use when no
calibration files exist; it is marked as such wherever it is shown.

Frames and units: mm; image (u, v) px with the origin at the top-left pixel centre. Scan frames:
``"travel"`` = the sensor frame at encoder 0 with profile k shifted by ``encoder_mm`` along
``travel_dir`` (the simulated cell's workpiece frame), ``"base"`` = robot base
(``T_base_flange @ T_flange_cam @ p_cam``), ``"sensor"`` = no placement known (one profile, y = 0).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from core.camera import CameraModel, invert_T
from core.laser.plane import LightPlane
from core.laser.profile import Profile, reconstruct_profile, sensor_frame
from core.laser.scan import ScanAssembler
from core.laser.stripe import (FLAG_DOUBLED, FLAG_SATURATED, StripeParams, StripePoints, extract_stripe,
                               intensity_image)

FLAG_LOST = 8
FLAG_NAMES_LIVE = {1: "saturated", 2: "weak", 4: "doubled", FLAG_LOST: "lost"}

#: simulated scenes whose frames are laser-line images of the profile sensor rig
LASER_SCENES = ("cell", "concave")
NOMINAL_SOURCE = "simulator nominal"
FILES_SOURCE = "calibration files"

INTENSITY_HALF_ROWS = 2   #: rows either side of the interpolated row sampled at a lost column


@dataclass(frozen=True)
class LaserCalibration:
    """What a live profiler needs: camera model, light plane (camera frame), optional hand-eye.

    Attributes:
        camera: intrinsics and image size.
        plane: the light plane ``n . X = d`` in the camera frame (mm).
        T_flange_cam: hand-eye (eye-in-hand) for robot-base scans, 4x4 mm, or None.
        source: ``"calibration files"`` or ``"simulator nominal"``.
        label: what to show the user, e.g. "camera.json + light_plane.json".
        laser_origin_sensor_mm: the laser emitter's position in the sensor frame (x, z) when known
            (the simulator's rig), else None (the light plane does not fix the emitter).
        scene: the simulated scene a nominal calibration belongs to ("" for files).
    """

    camera: CameraModel
    plane: LightPlane
    T_flange_cam: np.ndarray | None = None
    source: str = FILES_SOURCE
    label: str = ""
    laser_origin_sensor_mm: tuple[float, float] | None = None
    scene: str = ""

    @property
    def nominal(self) -> bool:
        return self.source == NOMINAL_SOURCE

    def describe(self) -> str:
        """"calibration files (camera.json + light_plane.json)" or "simulator nominal (...)"."""
        return f"{self.source} ({self.label})" if self.label else self.source


def nominal_calibration_for(scene: Any) -> LaserCalibration | None:
    """The simulator's exact camera and light plane for a simulated laser scene, or None.

    ``scene``: a scene name ("cell", "concave", also "sim:cell") or a scene object with a ``rig``
    (``core.sim.profile_sensor.ProfileSensorRig``), whose own rig is then used. The result is
    marked ``source="simulator nominal"``: it is not a calibration, only the simulator's truth of
    its own rig, for running the pipeline on simulated frames before anything was calibrated.
    """
    from core.sim.profile_sensor import ProfileSensorRig

    rig = getattr(scene, "rig", None)
    name = getattr(scene, "name", scene) if rig is not None else scene
    if isinstance(name, str) and name.startswith("sim:"):
        name = name[4:]
    if rig is None:
        if name not in LASER_SCENES:
            return None
        rig = ProfileSensorRig()
    if not isinstance(rig, ProfileSensorRig):
        return None
    n, d = rig.light_plane_cam()
    return LaserCalibration(rig.camera, LightPlane(n, d), None, NOMINAL_SOURCE,
                            f"scene {name}, no calibration files",
                            (0.0, float(rig.laser_standoff_mm)), str(name))


@dataclass
class LiveProfile:
    """One frame's measured profile (see the module docstring for the per-column arrays)."""

    index: int | None
    u_px: np.ndarray          #: (W,) column index
    v_px: np.ndarray          #: (W,) stripe row (px), NaN where lost
    x_mm: np.ndarray          #: (W,) sensor frame
    z_mm: np.ndarray          #: (W,) sensor frame, NaN where lost
    intensity: np.ndarray     #: (W,) raw DN
    flags: np.ndarray         #: (W,) int32
    points_scan: np.ndarray   #: (M, 3) measured points in the scan frame
    scan_frame: str           #: "travel", "base" or "sensor"
    profile: Profile          #: the measured points (core.laser.profile.Profile)
    stripe: StripePoints      #: the detector's output (all points, with flags)
    stripe_ms: float
    profile_ms: float
    total_ms: float
    extent: tuple[int, int] = (0, 0)  #: first and one-past-last measured column
    calibration: str = ""     #: ``LaserCalibration.describe()`` of what measured it
    meta: dict = field(default_factory=dict)   #: ``{"calibration": LaserCalibration}``

    @property
    def measured(self) -> np.ndarray:
        """(W,) bool: columns with a measured height."""
        return (self.flags & FLAG_LOST) == 0

    @property
    def n_points(self) -> int:
        return int(len(self.points_scan))

    @property
    def lost_fraction(self) -> float:
        """Lost columns / columns between the first and last measured one (1.0 without any)."""
        a, b = self.extent
        if b <= a:
            return 1.0
        return float(np.count_nonzero(self.flags[a:b] & FLAG_LOST)) / (b - a)

    def meta_profile(self) -> dict:
        """The per-column arrays for ``Frame.meta["profile"]`` (rounded: 0.1 um, 0.01 DN, 0.001 px)."""
        return {"x_mm": np.round(self.x_mm, 4), "z_mm": np.round(self.z_mm, 4),
                "intensity": np.round(self.intensity, 2), "flags": self.flags.astype(np.int32),
                "v_px": np.round(self.v_px, 3), "frame": "sensor", "calibration": self.calibration}

    def figures(self) -> dict[str, float]:
        """Figures for ``Frame.meta["figures"]``."""
        return {"Profile points": self.n_points, "Lost (%)": round(100.0 * self.lost_fraction, 2),
                "Processing (ms)": round(self.total_ms, 2)}


class LiveProfiler:
    """Stripe -> profile -> scan points for one image at a time; thread-safe (no mutable state).

    Args:
        calibration: camera, light plane, optional hand-eye (``LaserCalibration``).
        stripe_params: detector settings (default ``StripeParams()``: one point per column).
        lost_flags: stripe flags that make a column lost (default doubled).
        travel_dir: direction of the encoder travel in the sensor frame (default +y, the plane's
            normal: a scan perpendicular to the line).
    """

    def __init__(self, calibration: LaserCalibration, stripe_params: StripeParams | None = None,
                 lost_flags: int = FLAG_DOUBLED, travel_dir: tuple[float, float, float] = (0.0, 1.0, 0.0)) -> None:
        self.calibration = calibration
        self.camera = calibration.camera
        self.plane = calibration.plane
        self.stripe_params = stripe_params or StripeParams()
        self.lost_flags = int(lost_flags)
        self.T_cam_sensor = sensor_frame(self.plane)
        self._encoder = ScanAssembler(self.T_cam_sensor, mode="encoder", travel_dir=travel_dir)
        self._robot = (ScanAssembler(self.T_cam_sensor, mode="robot", T_flange_cam=calibration.T_flange_cam)
                       if calibration.T_flange_cam is not None else None)

    @property
    def image_size(self) -> tuple[int, int]:
        return self.camera.size

    def check_image(self, image: np.ndarray) -> str:
        """'' when the image fits the calibration, else a message a technician understands."""
        h, w = image.shape[:2]
        if (w, h) != tuple(self.camera.size):
            return (f"The images are {w}x{h} px but the camera calibration is for {self.camera.size[0]}x"
                    f"{self.camera.size[1]} px: use the calibration of this camera and resolution.")
        return ""

    def process(self, image: np.ndarray, encoder_mm: float | None = None, T_base_flange: Any = None,
                index: int | None = None) -> LiveProfile:
        """Measure one image (see the module docstring). Raises ValueError if the image does not
        fit the calibration (``check_image`` says why)."""
        problem = self.check_image(image)
        if problem:
            raise ValueError(problem)
        t0 = time.perf_counter()
        st = extract_stripe(image, self.stripe_params)
        t1 = time.perf_counter()
        W = int(image.shape[1])
        cols = np.arange(W)
        flags = np.full(W, FLAG_LOST, np.int32)
        v = np.full(W, np.nan)
        intensity = np.full(W, np.nan)
        x = np.full(W, np.nan)
        z = np.full(W, np.nan)
        prof = reconstruct_profile(self.camera, self.plane, st, self.T_cam_sensor, drop_flags=self.lost_flags)
        if len(st):
            c = np.clip(np.rint(st.u).astype(np.int64), 0, W - 1)
            flags[c] = st.flags
            intensity[c] = st.intensity
            lost_pt = (st.flags & self.lost_flags) != 0
            flags[c[lost_pt]] |= FLAG_LOST
            v[c[~lost_pt]] = st.v[~lost_pt]
        if len(prof):
            pc = np.clip(np.rint(prof.uv[:, 0]).astype(np.int64), 0, W - 1)
            x[pc], z[pc] = prof.points_sensor[:, 0], prof.points_sensor[:, 2]
        # a point whose ray missed the plane is lost too
        flags[~np.isfinite(z)] |= FLAG_LOST
        v[~np.isfinite(z)] = np.nan
        meas = np.flatnonzero(np.isfinite(z))
        extent = (int(meas[0]), int(meas[-1]) + 1) if len(meas) else (0, 0)
        if len(meas) >= 2:
            a, b = extent
            gap = np.flatnonzero(~np.isfinite(z[a:b])) + a
            if len(gap):
                vi = np.interp(gap.astype(float), meas.astype(float), v[meas])
                self._sample_lost(image, gap, vi, intensity, flags)
                est = reconstruct_profile(self.camera, self.plane, np.column_stack([gap.astype(float), vi]),
                                          self.T_cam_sensor)
                if len(est):
                    ec = np.clip(np.rint(est.uv[:, 0]).astype(np.int64), 0, W - 1)
                    x[ec] = est.points_sensor[:, 0]
        points, frame = self._place(prof, encoder_mm, T_base_flange)
        t2 = time.perf_counter()
        return LiveProfile(index, cols.astype(float), v, x, z, intensity, flags, points, frame, prof, st,
                           1e3 * (t1 - t0), 1e3 * (t2 - t1), 1e3 * (t2 - t0), extent, self.calibration.describe(),
                           {"calibration": self.calibration})

    def _sample_lost(self, image: np.ndarray, cols: np.ndarray, v: np.ndarray, intensity: np.ndarray,
                     flags: np.ndarray) -> None:
        """Raw peak near row ``v`` of each lost column that has no detector intensity (in place)."""
        need = ~np.isfinite(intensity[cols])
        if not need.any():
            return
        cols, v = cols[need], v[need]
        img = image
        if img.ndim == 3:
            img, _ = intensity_image(image, self.stripe_params.channel, self.stripe_params)
        H = img.shape[0]
        rows = np.clip(np.rint(v).astype(np.int64)[:, None] + np.arange(-INTENSITY_HALF_ROWS, INTENSITY_HALF_ROWS + 1),
                       0, H - 1)
        peak = np.asarray(img)[rows, cols[:, None]].max(axis=1).astype(np.float64)
        intensity[cols] = peak
        top = float(np.iinfo(img.dtype).max) if np.issubdtype(np.asarray(img).dtype, np.integer) else np.inf
        flags[cols[peak >= top]] |= FLAG_SATURATED

    def _place(self, prof: Profile, encoder_mm: float | None, T_base_flange: Any) -> tuple[np.ndarray, str]:
        if not len(prof):
            return np.zeros((0, 3)), "sensor"
        if T_base_flange is not None and self._robot is not None:
            return self._robot.place(prof, {"T_base_flange": T_base_flange}), "base"
        if encoder_mm is not None:
            return self._encoder.place(prof, {"encoder_mm": float(encoder_mm)}), "travel"
        return prof.points_sensor.copy(), "sensor"

    def repair_geometry(self):
        """``core.laser.repair.RepairGeometry`` of this rig (see ``repair_geometry_for``)."""
        return repair_geometry_for(self.calibration)


def repair_geometry_for(calibration: LaserCalibration):
    """``core.laser.repair.RepairGeometry`` of a calibrated rig: the camera centre from the
    calibration (sensor frame, mm), the laser emitter from the simulator's rig when nominal, else
    the repair's default (a light plane does not fix where along it the emitter sits)."""
    import dataclasses

    from core.laser.repair import RepairGeometry

    cam = invert_T(sensor_frame(calibration.plane))[:3, 3]
    geo = RepairGeometry(cam_x_mm=float(cam[0]), cam_y_mm=float(abs(cam[1])), cam_z_mm=float(cam[2]))
    if calibration.laser_origin_sensor_mm is not None:
        lx, lz = calibration.laser_origin_sensor_mm
        geo = dataclasses.replace(geo, laser_x_mm=float(lx), laser_z_mm=float(lz))
    return geo


def resample_profile(x_mm: np.ndarray, z_mm: np.ndarray, intensity: np.ndarray, flags: np.ndarray,
                     grid_x_mm: np.ndarray, max_gap_mm: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A per-column profile on a regular x grid (linear interpolation), for repair and height maps.

    Returns ``(z, intensity, usable, lost)`` on ``grid_x_mm``: ``z`` NaN where the nearest column
    is lost, where measured columns are more than ``max_gap_mm`` apart, and outside the measured
    range; ``intensity`` interpolated over the columns that have one; ``usable`` False where the
    nearest column is saturated or has no intensity; ``lost`` = z NaN inside the profile's extent
    of known x (points there can be repaired; outside it they stay NaN, not lost).
    """
    x = np.asarray(x_mm, float)
    zc = np.asarray(z_mm, float)
    ic = np.asarray(intensity, float)
    fl = np.asarray(flags, np.int64)
    g = np.asarray(grid_x_mm, float)
    n = g.size
    known = np.isfinite(x)
    nan = np.full(n, np.nan)
    if np.count_nonzero(known) < 2:
        return nan, nan.copy(), np.zeros(n, bool), np.zeros(n, bool)
    o = np.argsort(x[known])
    xk, zk, ik, fk = x[known][o], zc[known][o], ic[known][o], fl[known][o]
    # nearest column of every grid point
    j = np.clip(np.searchsorted(xk, g), 1, len(xk) - 1)
    j = np.where(np.abs(g - xk[j - 1]) <= np.abs(xk[j] - g), j - 1, j)
    tol = 1e-4     # mm: float32 storage of x
    inside = (g >= xk[0] - tol) & (g <= xk[-1] + tol)
    m = np.isfinite(zk) & ((fk & FLAG_LOST) == 0)
    z = nan.copy()
    if np.count_nonzero(m) >= 2:
        xm, zm = xk[m], zk[m]
        z = np.interp(g, xm, zm, left=np.nan, right=np.nan)
        k = np.clip(np.searchsorted(xm, g), 1, len(xm) - 1)
        on_point = (np.abs(g - xm[k - 1]) <= tol) | (np.abs(g - xm[k]) <= tol)
        z[on_point] = np.where(np.abs(g - xm[k - 1]) <= tol, zm[k - 1], zm[k])[on_point]
        z[((xm[k] - xm[k - 1]) > max_gap_mm) & ~on_point] = np.nan
    z[~m[j] | ~inside] = np.nan
    hi = np.isfinite(ik)
    inten = nan.copy()
    if np.count_nonzero(hi) >= 2:
        xh = xk[hi]
        inten = np.interp(np.clip(g, xh[0], xh[-1]), xh, ik[hi])
        inten[(g < xh[0] - tol) | (g > xh[-1] + tol)] = np.nan
    inten[~inside] = np.nan
    usable = np.isfinite(inten) & ((fk[j] & FLAG_SATURATED) == 0) & np.isfinite(ik[j])
    lost = inside & ~np.isfinite(z)
    return z, inten, usable, lost


# =========================================================================== stored scans
@dataclass
class ProfileRow:
    """One measured profile kept for a scan: per-column sensor-frame data (float32 to keep a long
    scan small) and what places it (``encoder_mm``, ``T_base_flange``, ``t_s``: see
    ``core.laser.scan.ScanAssembler.place``)."""

    x_mm: np.ndarray
    z_mm: np.ndarray
    intensity: np.ndarray
    flags: np.ndarray
    encoder_mm: float | None = None
    T_base_flange: Any = None
    t_s: float | None = None

    @staticmethod
    def from_live(lp: LiveProfile, encoder_mm: float | None = None, T_base_flange: Any = None,
                  t_s: float | None = None) -> "ProfileRow":
        return ProfileRow(lp.x_mm.astype(np.float32), lp.z_mm.astype(np.float32), lp.intensity.astype(np.float32),
                          lp.flags.astype(np.int16), encoder_mm, T_base_flange, t_s)

    def meta(self) -> dict:
        m: dict[str, Any] = {}
        if self.encoder_mm is not None:
            m["encoder_mm"] = self.encoder_mm
        if self.T_base_flange is not None:
            m["T_base_flange"] = self.T_base_flange
        return m


@dataclass
class AssembledScan:
    """A whole scan: measured and repaired points in the scan frame and the height map.

    Attributes:
        points: (N, 3) mm, measured points first, then repaired ones.
        intensity: (N,) raw DN (the resampled intensity for repaired points).
        repaired: (N,) bool, True for points filled in by the lost-data repair.
        heightmap: ``core.surface.heightmap.HeightMap`` of all points (mean per cell).
        repaired_mask: (rows, cols) bool, cells with repaired points only (no measured one).
        n_profiles, n_lost, n_repaired: rows; lost grid points (repair input); of them repaired.
        method: the repair used ("model", "mmo" or "none").
    """

    points: np.ndarray
    intensity: np.ndarray
    repaired: np.ndarray
    heightmap: Any
    repaired_mask: np.ndarray
    n_profiles: int
    n_lost: int
    n_repaired: int
    method: str
    dx_mm: float
    dy_mm: float


def _placed(assembler: ScanAssembler, ps: np.ndarray, row: ProfileRow) -> np.ndarray:
    """Sensor-frame points of a row placed in the scan frame by ``assembler`` (its own maths)."""
    from core.camera import apply_T

    pc = apply_T(assembler.T_cam_sensor, ps)
    n = len(ps)
    prof = Profile(pc, ps, np.zeros((n, 2)), np.zeros(n), np.zeros(n), np.zeros(n, np.int32), assembler.T_cam_sensor)
    return assembler.place(prof, row.meta(), row.t_s)


def assemble_scan(rows: list[ProfileRow], assembler: ScanAssembler, dx_mm: float = 0.05, dy_mm: float | None = None,
                  method: str = "model", geometry: Any = None, grid_x_mm: np.ndarray | None = None,
                  progress: Any = None) -> AssembledScan:
    """Measured profiles -> repaired rows -> points and height map (all from core.laser / core.surface).

    Lost columns (``FLAG_LOST``) are repaired row by row on a regular x grid of ``dx_mm`` with
    ``core.laser.repair.repair_scan`` (``method`` "model": paper 001's intensity model, with the
    rows' measured intensity; "mmo"; "none"). Measured points are kept as measured (never
    resampled); repaired grid points are added with ``repaired`` True. The height map bins all
    points at ``dx_mm`` x ``dy_mm`` (default: the median profile pitch, at least ``dx_mm``) with
    ``core.laser.scan.heightmap_from_points``; ``repaired_mask`` marks cells that only repaired
    points fill. ``grid_x_mm``: the repair's x grid (default: ``dx_mm`` steps over the 0.5..99.5 %
    range of the rows' x).
    """
    from core.errors import InputError
    from core.laser.repair import REPAIRED, RepairGeometry, repair_scan
    from core.laser.scan import heightmap_from_points
    from core.progress import report

    if not rows:
        raise InputError("The scan is empty: no profile was measured yet.")
    P = len(rows)
    xs = np.concatenate([r.x_mm[np.isfinite(r.x_mm)] for r in rows]).astype(np.float64)
    if xs.size < 2:
        raise InputError("The scan has no measured points.")
    meas_pts, meas_int = [], []
    for r in rows:
        ok = np.isfinite(r.z_mm) & ((r.flags & FLAG_LOST) == 0)
        ps = np.column_stack([r.x_mm[ok], np.zeros(ok.sum()), r.z_mm[ok]]).astype(np.float64)
        meas_pts.append(_placed(assembler, ps, r))
        meas_int.append(r.intensity[ok].astype(np.float64))
    rep_pts, rep_int = [np.zeros((0, 3))], [np.zeros(0)]
    n_lost = n_rep = 0
    if method in ("model", "mmo"):
        if grid_x_mm is None:
            lo, hi = np.percentile(xs, [0.5, 99.5])
            grid = np.arange(lo, hi + 0.5 * dx_mm, dx_mm)
        else:
            grid = np.asarray(grid_x_mm, np.float64)
        Z = np.full((P, grid.size), np.nan)
        I = np.full((P, grid.size), np.nan)
        U = np.zeros((P, grid.size), bool)
        L = np.zeros((P, grid.size), bool)
        for i, r in enumerate(rows):
            Z[i], I[i], U[i], L[i] = resample_profile(r.x_mm, r.z_mm, r.intensity, r.flags, grid)
        report(progress, 0.1, f"repairing {P} profiles")
        rs = repair_scan(grid, Z, I, U, method=method, geometry=geometry or RepairGeometry(), progress=progress)
        n_lost = int(L.sum())
        for i, r in enumerate(rows):
            m = (rs.status[i] == REPAIRED) & L[i]
            if m.any():
                ps = np.column_stack([grid[m], np.zeros(m.sum()), rs.z_mm[i, m]])
                rep_pts.append(_placed(assembler, ps, r))
                rep_int.append(I[i, m])
                n_rep += int(m.sum())
    elif method != "none":
        raise InputError(f"Unknown repair method '{method}'; use model, mmo or none.")
    report(progress, 0.8, "height map")
    measured = np.vstack(meas_pts)
    if not len(measured):
        raise InputError("The scan has no measured points.")
    repaired = np.vstack(rep_pts)
    pts = np.vstack([measured, repaired])
    inten = np.concatenate(meas_int + rep_int)
    flag = np.concatenate([np.zeros(len(measured), bool), np.ones(len(repaired), bool)])
    if dy_mm is None:
        origins = np.vstack([_placed(assembler, np.zeros((1, 3)), r) for r in rows])
        step = np.linalg.norm(np.diff(origins, axis=0), axis=1)
        step = step[step > 1e-9]
        dy_mm = float(np.median(step)) if step.size else dx_mm
        dy_mm = max(dy_mm, dx_mm)
    ok = np.isfinite(pts).all(axis=1)
    lo3, hi3 = pts[ok].min(axis=0), pts[ok].max(axis=0)
    xr, yr = (float(lo3[0]), float(hi3[0])), (float(lo3[1]), float(hi3[1]))
    hm = heightmap_from_points(pts, dx_mm, dy_mm, xr, yr)
    hm_meas = heightmap_from_points(measured, dx_mm, dy_mm, xr, yr)
    mask = np.isnan(hm_meas.z_mm) & np.isfinite(hm.z_mm)
    hm.meta.pop("count", None)
    report(progress, 1.0, "done")
    return AssembledScan(pts, inten, flag, hm, mask, P, n_lost, n_rep, method, float(dx_mm), float(dy_mm))
