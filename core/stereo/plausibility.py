"""Plausibility checks of a weld-pool reconstruction: warnings, never silent, never refusals.

A preset (dot-matrix) calibration made with the wrong dot pitch (``--pitch-mm 2`` on the 1 mm
target) triangulates perfectly consistent pairs - every residual is small - but scales x and z
(the target's axes) by the pitch error while y (the stage axis) keeps its true scale: the pool
comes out twice too deep and twice too long, and nothing in the matching can notice. Two
independent checks catch it:

* ``calibration_warnings``: (1) the calibration's **target record** (``meta["target"]``: its
  name such as ``dot_matrix_1mm`` and its ``pitch_mm``) against the pitch the lookup uses; (2) its
  **geometry**: the dot centroids of every plane are projections of known 3-D points
  (a * pitch, y_stage, b * pitch), so a pinhole camera can be fitted to them (DLT) for each camera.
  Real cameras have square pixels and no skew; with a wrong pitch the world is stretched along
  x and z only, which no rotation can absorb, and the fitted camera needs non-square, skewed
  pixels (the QA's 2 mm calibration of the 1 mm target: fx/fy = 0.91, skew 0.14; correct: 1.0000
  and 0.0000). The pitch that makes both cameras square again is reported.
* ``pool_warnings``: the reconstructed pool against ``PoolLimits``, ranges of a GMAW pool
  (width, length, depth and the depth/width and length/width ratios), configurable.

Units: mm; image px for the camera fit.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, fields

import numpy as np

#: relative disagreement of pitches (record, geometry) that gives a warning
PITCH_TOLERANCE = 0.03


@dataclass
class PoolLimits:
    """Plausible ranges (lo, hi) of a GMAW weld pool; None = unbounded. A reconstructed pool
    outside them gets a warning (the result is still returned).

    Defaults: a GMAW pool is 2-20 mm wide and 2-40 mm long; its surface is depressed by less
    than a quarter of its width (the simulator's pool: 1.36 / 8.5 = 0.16) and it is at most
    2.5 times as long as wide at usual travel speeds (simulator: 1.45).
    """

    width_mm: tuple[float | None, float | None] = (2.0, 20.0)
    length_mm: tuple[float | None, float | None] = (2.0, 40.0)
    depth_mm: tuple[float | None, float | None] = (-0.2, 3.0)
    depth_to_width: tuple[float | None, float | None] = (None, 0.25)
    length_to_width: tuple[float | None, float | None] = (0.7, 2.5)

    @classmethod
    def names(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    def with_limit(self, text: str) -> "PoolLimits":
        """A copy with one limit changed from ``"name=lo:hi"`` (either side may be empty =
        unbounded), e.g. ``"depth_to_width=:0.4"``. Raises ValueError with a readable text."""
        name, sep, rng = text.partition("=")
        name = name.strip()
        if not sep or name not in self.names():
            raise ValueError(f"'{text}': expected NAME=LO:HI with NAME one of {', '.join(self.names())}")
        lo_s, sep2, hi_s = rng.partition(":")
        if not sep2:
            raise ValueError(f"'{text}': the range must be LO:HI (e.g. {name}=0:0.4; empty = unbounded)")
        try:
            lo = float(lo_s) if lo_s.strip() else None
            hi = float(hi_s) if hi_s.strip() else None
        except ValueError:
            raise ValueError(f"'{text}': LO and HI must be numbers") from None
        if lo is not None and hi is not None and lo > hi:
            raise ValueError(f"'{text}': LO is above HI")
        return PoolLimits(**{**{f: getattr(self, f) for f in self.names()}, name: (lo, hi)})


_LABELS = {"width_mm": ("width", " mm"), "length_mm": ("length", " mm"), "depth_mm": ("depth", " mm"),
           "depth_to_width": ("depth/width", ""), "length_to_width": ("length/width", "")}


def _range_text(lo: float | None, hi: float | None, unit: str) -> str:
    if lo is None:
        return f"at most {hi:g}{unit}"
    if hi is None:
        return f"at least {lo:g}{unit}"
    return f"{lo:g} to {hi:g}{unit}"


def pool_warnings(depth_mm: float, width_mm: float, length_mm: float, limits: PoolLimits | None = None) -> list[str]:
    """One warning (or none) listing every measure of the pool outside ``limits``."""
    lim = limits or PoolLimits()
    ok_w = width_mm is not None and np.isfinite(width_mm) and width_mm > 0
    vals = {"width_mm": width_mm, "length_mm": length_mm, "depth_mm": depth_mm,
            "depth_to_width": depth_mm / width_mm if ok_w else float("nan"),
            "length_to_width": length_mm / width_mm if ok_w else float("nan")}
    bad = []
    for name, v in vals.items():
        lo, hi = getattr(lim, name)
        if v is None or not np.isfinite(v):
            continue
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            label, unit = _LABELS[name]
            bad.append(f"{label} {v:.2f}{unit} (expected {_range_text(lo, hi, unit)})")
    if not bad:
        return []
    return [f"The reconstructed pool is implausible for a GMAW weld pool: {'; '.join(bad)}. Check the calibration "
            "(dot pitch, stage positions) and that the pair shows a weld pool; if this pool is genuine, widen the "
            "limits (weldscope pool --limit NAME=LO:HI)."]


# ---------------------------------------------------------------------------- calibration
_NAME_PITCH = re.compile(r"(\d+(?:[.,]\d+)?)\s*mm", re.IGNORECASE)


def _pitch_in_text(text: str) -> float | None:
    m = _NAME_PITCH.search(text or "")
    return float(m.group(1).replace(",", ".")) if m else None


def _differ(a: float, b: float, tol: float = PITCH_TOLERANCE) -> bool:
    return abs(a - b) > tol * max(abs(a), abs(b), 1e-12)


def target_record_warnings(cal, name: str = "the calibration") -> list[str]:
    """Warnings when the calibration's target record (``meta["target"]``: name, pitch_mm)
    disagrees with the pitch its lookup uses (``cal.pitch_mm``)."""
    pitch = float(cal.pitch_mm)
    t = (getattr(cal, "meta", None) or {}).get("target")
    if not isinstance(t, dict):
        return []
    out = []
    tname = str(t.get("name") or "")
    named = _pitch_in_text(tname) if tname else None
    rec = t.get("pitch_mm")
    try:
        rec = float(rec) if rec is not None else None
    except (TypeError, ValueError):
        rec = None
    if rec is not None and _differ(rec, pitch):
        out.append(f"{name} uses a dot pitch of {pitch:g} mm but its target record says {rec:g} mm.")
    if named is not None and _differ(named, pitch):
        out.append(f"{name} was made with the target '{tname}' (a {named:g} mm dot matrix) but uses a dot pitch of "
                   f"{pitch:g} mm: every length and the depth are scaled by {pitch / named:.3g}. Recalibrate with "
                   f"--pitch-mm {named:g} (weldscope calibrate preset-stereo).")
    return out


def fit_camera_intrinsics(world_mm: np.ndarray, uv_px: np.ndarray, max_points: int = 4000,
                          seed: int = 0) -> tuple[np.ndarray, float]:
    """Pinhole camera fitted to 3-D / 2-D correspondences (normalised DLT, no distortion):
    (the 3x3 left block M of the projection matrix, rms reprojection error px)."""
    X = np.asarray(world_mm, float).reshape(-1, 3)
    uv = np.asarray(uv_px, float).reshape(-1, 2)
    if len(X) > max_points:
        sel = np.random.default_rng(seed).choice(len(X), max_points, replace=False)
        X, uv = X[sel], uv[sel]
    n = len(X)
    mX = X.mean(0)
    sX = np.sqrt(((X - mX) ** 2).sum(1).mean() / 3) or 1.0
    mu = uv.mean(0)
    su = np.sqrt(((uv - mu) ** 2).sum(1).mean() / 2) or 1.0
    Xh = np.column_stack([(X - mX) / sX, np.ones(n)])
    un = (uv - mu) / su
    A = np.zeros((2 * n, 12))
    A[0::2, 0:4] = Xh
    A[0::2, 8:12] = -un[:, :1] * Xh
    A[1::2, 4:8] = Xh
    A[1::2, 8:12] = -un[:, 1:2] * Xh
    # smallest eigenvector of A^T A (12 x 12; the coordinates are normalised, so this is as
    # accurate as the SVD of A and ~100x faster for thousands of dots)
    P = np.linalg.eigh(A.T @ A)[1][:, 0].reshape(3, 4)
    T = np.array([[su, 0, mu[0]], [0, su, mu[1]], [0, 0, 1]])
    U = np.eye(4) / sX
    U[3, 3] = 1.0
    U[:3, 3] = -mX / sX
    P = T @ P @ U
    proj = P @ np.column_stack([X, np.ones(n)]).T
    rms = float(np.sqrt(np.mean(np.sum((proj[:2] / proj[2] - uv.T) ** 2, axis=0))))
    return P[:, :3], rms


def pixel_shape(M: np.ndarray) -> tuple[float, float]:
    """(fx / fy - 1, skew / fx) of the intrinsics K of M = K R (RQ decomposition)."""
    from scipy.linalg import rq

    K, _ = rq(M)
    K = K @ np.diag(np.sign(np.diag(K)))
    return float(K[0, 0] / K[1, 1] - 1.0), float(K[0, 1] / K[0, 0])


def square_pixel_pitch_factor(Ms: list[np.ndarray]) -> float:
    """k such that the cameras M diag(1/k, 1, 1/k) (world x and z rescaled by k, y kept) have
    the most nearly square, unskewed pixels: the true pitch is k times the assumed one."""
    from scipy.optimize import minimize_scalar

    def cost(lk: float) -> float:
        d = np.diag([np.exp(-lk), 1.0, np.exp(-lk)])
        return float(sum(a * a + s * s for a, s in (pixel_shape(M @ d) for M in Ms)))

    r = minimize_scalar(cost, bounds=(np.log(0.1), np.log(10.0)), method="bounded", options={"xatol": 1e-5})
    return float(np.exp(r.x))


def geometry_warnings(cal, name: str = "the calibration", tol: float = PITCH_TOLERANCE) -> tuple[list[str], dict]:
    """The square-pixel check of a preset calibration (module docstring): (warnings, figures)."""
    Ms, shapes, rms = [], [], []
    for side in ("left", "right"):
        g = cal.grid(side)
        m = np.isfinite(g[..., 0])
        p, ib, ia = np.nonzero(m)
        if len(p) < 50 or len(np.unique(p)) < 2:
            return [], {}
        X = np.column_stack([(ia + cal.a_min) * cal.pitch_mm, cal.planes_y_mm[p], (ib + cal.b_min) * cal.pitch_mm])
        M, r = fit_camera_intrinsics(X, g[m])
        Ms.append(M)
        shapes.append(pixel_shape(M))
        rms.append(r)
    k = square_pixel_pitch_factor(Ms)
    figures = {"aspect_minus_1": [s[0] for s in shapes], "skew": [s[1] for s in shapes], "dlt_rms_px": rms,
               "pitch_factor": k, "square_pixel_pitch_mm": k * float(cal.pitch_mm)}
    distorted = all(max(abs(a), abs(s)) > tol for a, s in shapes)
    if not (distorted and _differ(k, 1.0, tol)):
        return [], figures
    pitch = float(cal.pitch_mm)
    return [f"{name} is geometrically inconsistent: with its {pitch:g} mm dot pitch and its stage positions the "
            f"cameras would need skewed, non-square pixels (fx/fy {1 + shapes[0][0]:.3f} / {1 + shapes[1][0]:.3f}, skew "
            f"{shapes[0][1]:+.3f} / {shapes[1][1]:+.3f}; real cameras 1.000, 0.000). Its dots fit a pitch of "
            f"{k * pitch:.2f} mm (or stage steps x{1 / k:.3g}): lengths and the depth are off by x{1 / k:.3g}. "
            "Recalibrate with the target's true pitch (--pitch-mm) and stage positions."], figures


def calibration_warnings(cal, name: str = "the calibration") -> list[str]:
    """Target-record and geometry warnings of a preset calibration ([] for other kinds)."""
    if not (hasattr(cal, "grid_left") and hasattr(cal, "pitch_mm")):
        return []
    out = target_record_warnings(cal, name)
    try:
        out += geometry_warnings(cal, name)[0]
    except (np.linalg.LinAlgError, ValueError):      # degenerate dot sets: no verdict
        pass
    return out
