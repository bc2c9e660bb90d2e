"""Deviation in mm, per-frame confidence, outlier rejection and a light temporal filter.

delta = seam - arc centreline (px, positive to the image right, i.e. seam right of the torch),
converted to mm in one of two ways:

* ``PixelScale(mm_per_px)``: a set scale, e.g. the paper's 0.023 mm/px measured near the pool
  (section 6), or ``scale_from_working_distance(camera, distance)`` = distance / f_x;
* ``PlaneScale(camera, T_cam_work)``: from the camera calibration and the pose of the plate:
  the seam pixel and the arc centreline at the seam's row are back-projected onto the plate
  plane (z = 0 of the work frame) and their lateral (work X) distance is the deviation. Exact
  under perspective and lens distortion, which a fixed scale only approximates.

What the paper lacks, added here:

* ``frame_confidence``: the weakest of the stage qualities (arc fit, ROI2 classifier margin,
  seam-point checks), 0..1;
* ``DeviationFilter``: outlier rejection by an innovation gate against an alpha-beta
  (constant-rate) predictor, with re-acquisition after ``reacquire_frames`` consistent
  rejected values, a confirmation count before a fresh track is trusted, and the alpha-beta
  smoothing. Its **added latency**: none in steady state for a constant or constantly drifting
  deviation (a type-2 tracker has zero lag on ramps); after a step, the output reaches 90 % of
  the step ``step_response_frames()`` frames later than an unfiltered output would (2 frames
  with the defaults alpha 0.5, beta 0.1, i.e. 20 ms at 100 frames/s, 133 ms at 15 frames/s). ``mode="none"`` turns the smoothing off (zero added
  latency, gate and confirmation kept).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from core.camera import CameraModel, invert_T


# ----------------------------------------------------------------------------- scales
@dataclass(frozen=True)
class PixelScale:
    """A set lateral scale (mm per image column)."""

    mm_per_px: float = 0.023

    def lateral_mm(self, u_seam_px: float, v_seam_px: float, u_arc_px: float) -> float:
        return (u_seam_px - u_arc_px) * self.mm_per_px

    def describe(self) -> str:
        return f"{self.mm_per_px:.4f} mm/px"


def scale_from_working_distance(camera: CameraModel, distance_mm: float) -> PixelScale:
    """Scale at a working distance along the optical axis: distance / f_x (mm/px)."""
    return PixelScale(float(distance_mm) / camera.fx)


class PlaneScale:
    """Lateral deviation on the plate plane from the camera calibration and the plate pose.

    Args:
        camera: calibrated camera.
        T_cam_work: pose of the work frame (plate surface z = 0) in the camera frame (mm).
        lateral_axis: the work-frame direction of "positive deviation" (default +X).
    """

    def __init__(self, camera: CameraModel, T_cam_work: np.ndarray, lateral_axis=(1.0, 0.0, 0.0)) -> None:
        self.camera = camera
        self.T_cam_work = np.asarray(T_cam_work, float)
        self.T_work_cam = invert_T(self.T_cam_work)
        a = np.asarray(lateral_axis, float)
        self.axis = a / np.linalg.norm(a)

    def plate_points(self, uv: np.ndarray) -> np.ndarray:
        """Work-frame points (N, 3) on z = 0 seen at pixels uv (N, 2)."""
        d = self.camera.rays(np.asarray(uv, float).reshape(-1, 2))
        R, o = self.T_work_cam[:3, :3], self.T_work_cam[:3, 3]
        dw = d @ R.T
        t = -o[2] / dw[:, 2]
        return o + t[:, None] * dw

    def lateral_mm(self, u_seam_px: float, v_seam_px: float, u_arc_px: float) -> float:
        p = self.plate_points(np.array([[u_seam_px, v_seam_px], [u_arc_px, v_seam_px]]))
        return float((p[0] - p[1]) @ self.axis)

    def mm_per_px_at(self, u_px: float, v_px: float) -> float:
        p = self.plate_points(np.array([[u_px - 0.5, v_px], [u_px + 0.5, v_px]]))
        return float(abs((p[1] - p[0]) @ self.axis))

    def describe(self) -> str:
        return "camera calibration + plate plane"


# ----------------------------------------------------------------------------- confidence
def arc_quality(rms_px: float, n_points: int, u_p_px: float, u_ref_px: float | None,
                max_rms_px: float = 4.0, max_shift_px: float = 3.0) -> tuple[float, str]:
    """0..1 quality of the arc centreline: parabola residual, support, and agreement with the
    running reference column (the arc is fixed in a torch-mounted camera)."""
    if not np.isfinite(u_p_px) or n_points < 20:
        return 0.0, "no arc centreline"
    q = float(np.clip((max_rms_px - rms_px) / (0.5 * max_rms_px), 0.0, 1.0))
    if q < 0.5:
        return q, f"arc edge is not a parabola (residual {rms_px:.1f} px)"
    if u_ref_px is not None:
        shift = abs(u_p_px - u_ref_px)
        qs = float(np.clip((2 * max_shift_px - shift) / max_shift_px, 0.0, 1.0))
        if qs < q:
            return qs, f"arc centreline jumped {shift:.1f} px"
    return q, ""


def roi_quality(max_hog_score: float, n_windows: int) -> tuple[float, str]:
    """0..1 quality of ROI2 from the HOG SVM margin (1 = on the margin) and window support."""
    if n_windows <= 0:
        return 0.0, "no seam window found"
    q = float(np.clip(0.5 + 0.5 * max_hog_score, 0.0, 1.0)) * min(1.0, 0.5 + 0.25 * n_windows)
    return q, "" if q >= 0.5 else "weak seam-window evidence"


def frame_confidence(parts: dict[str, tuple[float, str]]) -> tuple[float, str]:
    """The weakest stage decides: (min quality, its reason)."""
    key = min(parts, key=lambda k: parts[k][0])
    q, why = parts[key]
    return float(q), (f"{key}: {why}" if why else "")


# ----------------------------------------------------------------------------- filter
@dataclass(frozen=True)
class FilterParams:
    mode: str = "alpha_beta"       #: "alpha_beta" or "none"
    alpha: float = 0.5
    beta: float = 0.1
    gate_mm: float = 0.15          #: smallest innovation gate
    gate_sigma: float = 6.0        #: gate in units of the running innovation spread
    reacquire_frames: int = 3      #: consistent rejected values that restart the track
    confirm_frames: int = 2        #: consistent values before a fresh track is sent
    max_gap_s: float = 0.5         #: restart the track after this long without an accepted value


@dataclass
class FilterOutput:
    accepted: bool                 #: the measurement passed the gate
    valid: bool                    #: a value may be sent (accepted and the track confirmed)
    value_mm: float                #: filtered deviation (nan when not valid)
    reason: str = ""


class DeviationFilter:
    """Outlier gate + alpha-beta smoother over the per-frame deviations (see module docstring)."""

    def __init__(self, params: FilterParams = FilterParams()) -> None:
        self.p = params
        self.reset()

    def reset(self) -> None:
        self.x: float | None = None
        self.z_last = 0.0
        self.v = 0.0
        self.t: float | None = None
        self.spread = 0.0
        self.confirmed = 0
        self.rejected: deque[tuple[float, float]] = deque(maxlen=max(1, self.p.reacquire_frames))

    def _start(self, t: float, z: float, v: float = 0.0) -> None:
        self.x, self.v, self.t = z, v, t
        self.z_last = z
        self.spread = 0.0
        self.confirmed = 1
        self.rejected.clear()

    def update(self, t_s: float, z_mm: float) -> FilterOutput:
        p = self.p
        if self.x is None or self.t is None or t_s - self.t > p.max_gap_s:
            self._start(t_s, z_mm)
            ok = self.confirmed >= p.confirm_frames
            return FilterOutput(True, ok, z_mm if ok else float("nan"), "" if ok else "confirming a new track")
        dt = max(t_s - self.t, 1e-6)
        xp = self.x + self.v * dt
        r = z_mm - xp
        gate = max(p.gate_mm, p.gate_sigma * self.spread)
        # an outlier disagrees with the track's prediction *and* with the last accepted value:
        # a torch moved by the controller (the deviation changing frame by frame, faster than
        # the track has learned) still agrees with the previous frame
        if abs(r) > gate and abs(z_mm - self.z_last) > gate:
            self.rejected.append((t_s, z_mm))
            if len(self.rejected) >= p.reacquire_frames:
                zs = np.array([z for _, z in self.rejected])
                if np.ptp(zs) <= 2 * p.gate_mm:  # the seam really moved: restart on the new values
                    ts = np.array([t for t, _ in self.rejected])
                    dt_ = ts - ts.mean()  # line slope in closed form (no LAPACK call per frame)
                    slope = float((dt_ * (zs - zs.mean())).sum() / (dt_ * dt_).sum()) if np.ptp(ts) > 0 else 0.0
                    self._start(t_s, z_mm, slope)
                    self.confirmed = p.confirm_frames
                    return FilterOutput(True, True, z_mm, "re-acquired")
            return FilterOutput(False, False, float("nan"), f"outlier ({r:+.3f} mm from the track)")
        self.rejected.clear()
        self.z_last = z_mm
        self.spread = 0.9 * self.spread + 0.1 * abs(r) if self.confirmed > 1 else abs(r)
        if p.mode == "none":
            self.v = (z_mm - self.x) / dt if self.confirmed >= 1 else 0.0
            self.x = z_mm
        else:
            self.x = xp + p.alpha * r
            self.v = self.v + (p.beta / dt) * r
        self.t = t_s
        self.confirmed += 1
        ok = self.confirmed >= p.confirm_frames
        return FilterOutput(True, ok, float(self.x) if ok else float("nan"), "" if ok else "confirming a new track")


def step_response_frames(params: FilterParams = FilterParams(), level: float = 0.9, step_mm: float = 0.1) -> int:
    """Frames of added delay after a step of ``step_mm`` (inside the gate) before the output
    reaches ``level`` of it (0: on the step's own frame, as with smoothing off)."""
    f = DeviationFilter(params)
    for i in range(10):
        f.update(i * 0.01, 0.0)
    for k in range(1, 200):
        out = f.update((9 + k) * 0.01, step_mm)
        if out.valid and out.value_mm >= level * step_mm:
            return k - 1
    return 200
