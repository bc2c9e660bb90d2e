"""Light-plane calibration: the laser sheet as a plane in the camera frame (paper 000, least squares).

For each board pose the calibration target gives the board plane by PnP (camera calibration
known); the laser-stripe points that lie inside the printed pattern are back-projected
(undistorted rays) onto that plane, which gives 3-D points of the light plane. All poses are
pooled and the plane ``n . X = d`` (camera frame, mm, |n| = 1, d > 0) is fitted robustly:
least-median-of-squares on random triples (threshold-free), then an SVD (total least squares)
refit on the inliers. Residuals are point-to-plane distances (mm).

Degenerate pose sets: the lines of all poses must span the plane. When they lie (almost) on one
line (poses too alike, or the board only slid within its own plane) the plane can still rotate
about that line: ``fit_light_plane`` raises CalibrationError. Boards that are all nearly
parallel give parallel lines: the plane is still defined by their separation but a board-depth
error tilts it, so this is reported as a warning, as are two-pose sets.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from core.camera import CameraModel, apply_T, invert_T, make_T
from core.errors import CalibrationError, InputError
from core.progress import Progress, report

MIN_POINTS_PER_POSE = 20
MIN_POSES = 2
#: lines collinear when their spread across the main direction is below this (mm) ...
MIN_SPREAD_MM = 1.0
#: ... or below this fraction of their length
MIN_SPREAD_RATIO = 0.03
#: warn when the spread is below this fraction of the length
WARN_SPREAD_RATIO = 0.15
#: warn when all board normals lie within this angle (deg) of each other
WARN_PARALLEL_DEG = 5.0
#: a plane fit whose RMS exceeds this many pixels' worth of mm is not a laser plane
MAX_RMS_PX = 5.0
#: warn when the camera sees the plane at less than this angle (deg)
WARN_TRIANGULATION_DEG = 10.0
#: a pose's line points must lie on one straight line on the board: points further than this
#: (px, converted to mm at the board) from the robust line are not the laser line
LINE_TOL_PX = 3.0
#: a pose of which fewer than this fraction of line points fit the plane of the other poses is
#: left out of the fit (not the laser line, or the board moved between its two images)
MIN_POSE_INLIER_FRACTION = 0.5
#: widest line sigma (px) accepted in calibration views: on an oblique board close to the
#: camera the line is broader than on a workpiece (up to ~5 px on the simulated poses)
CALIB_MAX_WIDTH_PX = 6.0


# =========================================================================== plane
@dataclass
class LightPlane:
    """The laser light plane ``normal . X = distance_mm`` in the camera frame (mm).

    ``normal`` is a unit vector oriented so that ``distance_mm`` > 0 (the camera centre lies on
    the negative side).
    """

    normal: np.ndarray
    distance_mm: float

    def __post_init__(self) -> None:
        n = np.asarray(self.normal, float).reshape(3)
        nn = float(np.linalg.norm(n))
        if not np.isfinite(nn) or nn < 1e-12:
            raise ValueError("light plane normal must be a non-zero vector")
        n = n / nn
        d = float(self.distance_mm) / nn  # keep n . X = d for a non-unit input normal
        if d < 0:
            n, d = -n, -d
        self.normal = n
        self.distance_mm = d

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distances (mm) of (N, 3) camera-frame points to the plane."""
        return np.asarray(points, float).reshape(-1, 3) @ self.normal - self.distance_mm

    def intersect_rays(self, rays: np.ndarray, min_cos: float = 1e-3) -> np.ndarray:
        """Points (N, 3) where camera rays (N, 3 directions from the camera centre) meet the
        plane; NaN rows for rays (nearly) parallel to it or meeting it behind the camera."""
        r = np.asarray(rays, float).reshape(-1, 3)
        den = r @ self.normal
        rn = np.linalg.norm(r, axis=1)
        ok = np.abs(den) > min_cos * rn
        t = np.where(ok, self.distance_mm / np.where(ok, den, 1.0), np.nan)
        t = np.where(t > 0, t, np.nan)
        return r * t[:, None]

    def angle_to_axis_deg(self) -> float:
        """Angle (deg) between the camera's optical axis and the plane (the triangulation angle)."""
        return float(np.degrees(np.arcsin(min(1.0, abs(self.normal[2])))))

    @staticmethod
    def from_points(points: np.ndarray) -> tuple["LightPlane", np.ndarray]:
        """Total-least-squares plane through (N >= 3, 3) points; returns (plane, singular values)."""
        p = np.asarray(points, float).reshape(-1, 3)
        c = p.mean(axis=0)
        _, s, vt = np.linalg.svd(p - c, full_matrices=False)
        n = vt[2]
        return LightPlane(n, float(n @ c)), s


# =========================================================================== board
def board_pose(camera: CameraModel, image_points: np.ndarray, object_points: np.ndarray) -> tuple[np.ndarray, float]:
    """T_cam_board (4x4, mm) of a planar target by PnP, and the reprojection RMS (px).

    IPPE (the planar PnP solution) followed by Levenberg-Marquardt refinement.
    """
    ip = np.asarray(image_points, np.float64).reshape(-1, 1, 2)
    op = np.asarray(object_points, np.float64).reshape(-1, 1, 3)
    if len(ip) < 4:
        raise CalibrationError(f"Only {len(ip)} target points; at least 4 are needed for the board pose.")
    ok, rvec, tvec = cv2.solvePnP(op, ip, camera.K, camera.dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(op, ip, camera.K, camera.dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise CalibrationError("The board pose could not be computed (PnP failed).")
    rvec, tvec = cv2.solvePnPRefineLM(op, ip, camera.K, camera.dist, rvec, tvec)
    proj, _ = cv2.projectPoints(op, rvec, tvec, camera.K, camera.dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - ip.reshape(-1, 2)) ** 2, axis=1))))
    R, _ = cv2.Rodrigues(rvec)
    return make_T(R, tvec.reshape(3)), rms


def board_polygon_px(camera: CameraModel, T_cam_board: np.ndarray, extent_mm: tuple[float, float, float, float],
                     inset_mm: float = 0.0, samples_per_edge: int = 24) -> np.ndarray:
    """The outline of the board region ``extent_mm`` = (xmin, ymin, xmax, ymax) (board frame),
    shrunk by ``inset_mm``, projected into the image (distortion included): (M, 2) px."""
    x0, y0, x1, y1 = extent_mm
    x0, y0, x1, y1 = x0 + inset_mm, y0 + inset_mm, x1 - inset_mm, y1 - inset_mm
    t = np.linspace(0, 1, samples_per_edge, endpoint=False)
    edges = [np.column_stack([x0 + (x1 - x0) * t, np.full_like(t, y0)]),
             np.column_stack([np.full_like(t, x1), y0 + (y1 - y0) * t]),
             np.column_stack([x1 - (x1 - x0) * t, np.full_like(t, y1)]),
             np.column_stack([np.full_like(t, x0), y1 - (y1 - y0) * t])]
    xy = np.vstack(edges)
    pc = apply_T(T_cam_board, np.column_stack([xy, np.zeros(len(xy))]))
    return camera.project(pc)


def polygon_mask(polygon_px: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Bool mask (H, W) of the inside of an image polygon (M, 2) px."""
    w, h = size
    mask = np.zeros((h, w), np.uint8)
    pts = np.round(np.asarray(polygon_px, float) * 16).astype(np.int32).reshape(-1, 1, 2)
    cv2.fillPoly(mask, [pts], 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def points_on_board(camera: CameraModel, T_cam_board: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, 3, mm) where the rays through pixels ``uv`` meet the board plane z = 0."""
    n = T_cam_board[:3, 2]
    d = float(n @ T_cam_board[:3, 3])
    return LightPlane(n, d).intersect_rays(camera.rays(uv)) if len(uv) else np.zeros((0, 3))


@dataclass
class PoseObservation:
    """One board pose of a light-plane calibration.

    Attributes:
        name: the view's label (file stem or "live #3").
        T_cam_board: board pose (4x4, mm).
        reprojection_rms_px: PnP reprojection RMS of the target points (px).
        board_polygon_px: the board region used (M, 2) px, for overlays.
        stripe_uv: stripe points inside the board region (N, 2) px.
        points_cam: their back-projections on the board plane (N, 3) mm, camera frame.
        n_stripe: stripe points found in the whole image.
    """

    name: str
    T_cam_board: np.ndarray
    reprojection_rms_px: float
    board_polygon_px: np.ndarray
    stripe_uv: np.ndarray
    points_cam: np.ndarray
    n_stripe: int
    orientation_ambiguous: bool = False
    mm_per_px: float = float("nan")

    @property
    def n_points(self) -> int:
        return int(len(self.points_cam))

    @property
    def board_normal(self) -> np.ndarray:
        return self.T_cam_board[:3, 2].copy()


def observe_pose(
    camera: CameraModel,
    name: str,
    image_points: np.ndarray,
    object_points: np.ndarray,
    board_extent_mm: tuple[float, float, float, float],
    stripe_uv: np.ndarray,
    inset_mm: float = 0.0,
    min_points: int = MIN_POINTS_PER_POSE,
    keep_on_board: "callable | None" = None,
) -> PoseObservation:
    """Board pose + the stripe points inside the board region, back-projected onto the board.

    ``keep_on_board(xy_board_mm (N, 2), T_cam_board) -> bool (N,)`` may drop points further (the
    target's print edges, see ``print_edge_filter``). Raises CalibrationError when there is no
    stripe, or no stripe inside the board.
    """
    T, rms = board_pose(camera, image_points, object_points)
    poly = board_polygon_px(camera, T, board_extent_mm, inset_mm)
    uv = np.asarray(stripe_uv, float).reshape(-1, 2)
    label = name or "this view"
    if len(uv) < min_points:
        raise CalibrationError(
            f"no laser line in {label}: {len(uv)} line points were found, at least {min_points} are needed. Check "
            "that the laser is on and crosses the board, and that its line is brighter than the board (reduce the "
            "exposure if the board is white-saturated).")
    inside = polygon_mask(poly, camera.size)
    ui = np.clip(np.rint(uv[:, 0]).astype(int), 0, camera.width - 1)
    vi = np.clip(np.rint(uv[:, 1]).astype(int), 0, camera.height - 1)
    keep = inside[vi, ui]
    if int(keep.sum()) < min_points:
        raise CalibrationError(
            f"the laser line does not cross the board in {label} (found {len(uv)} line points, "
            f"{int(keep.sum())} inside the board; at least {min_points} are needed). Move the board so "
            "that the laser line runs across its printed pattern.")
    pts = points_on_board(camera, T, uv[keep])
    ok = np.all(np.isfinite(pts), axis=1)
    mm_per_px = float(np.median(pts[ok, 2]) / camera.fx) if ok.any() else float("nan")
    pb = apply_T(invert_T(T), np.where(ok[:, None], pts, 0.0))[:, :2]
    # the laser sheet meets the flat board in one straight line: anything else is not the laser
    if ok.sum() >= 2 and np.isfinite(mm_per_px):
        on_line = np.zeros(len(pts), bool)
        on_line[ok] = straight_line_inliers(pb[ok], LINE_TOL_PX * mm_per_px)
        if int(on_line.sum()) < min_points:
            raise CalibrationError(
                f"no laser line in {label}: the {int(ok.sum())} bright points found on the board do not lie on one "
                f"straight line (at most {int(on_line.sum())} within {LINE_TOL_PX:.0f} px of a line; at least "
                f"{min_points} are needed). They are board texture or reflections, not the laser: check that the "
                "laser is on and crosses the board.")
        ok = on_line
    if keep_on_board is not None and ok.any():
        sel = np.zeros(len(pts), bool)
        sel[np.nonzero(ok)[0]] = keep_on_board(pb[ok], T)
        if int(sel.sum()) >= min_points:
            ok = sel
    pts = pts[ok]
    return PoseObservation(name, T, rms, poly, uv[keep][ok], pts, int(len(uv)), mm_per_px=mm_per_px)


def straight_line_inliers(xy: np.ndarray, tol: float, n_trials: int = 256, seed: int = 0) -> np.ndarray:
    """Points (N, 2) within ``tol`` of the best straight line through them (most inliers among
    lines through random pairs, then refitted by total least squares on its inliers)."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    n = len(xy)
    if n < 2:
        return np.ones(n, bool)
    rng = np.random.default_rng(seed)
    i, j = rng.integers(0, n, (2, n_trials))
    d = xy[j] - xy[i]
    ln = np.hypot(d[:, 0], d[:, 1])
    good = ln > 1e-9
    if not good.any():
        return np.ones(n, bool)
    nrm = np.column_stack([-d[good, 1], d[good, 0]]) / ln[good, None]   # (M, 2) unit normals
    c = np.sum(nrm * xy[i[good]], axis=1)                                 # (M,)
    count = (np.abs(xy @ nrm.T - c[None, :]) <= tol).sum(axis=0)
    best = int(np.argmax(count))
    inl = np.abs(xy @ nrm[best] - c[best]) <= tol
    for _ in range(2):
        if inl.sum() < 2:
            break
        p = xy[inl]
        m = p.mean(axis=0)
        _u, _s, vt = np.linalg.svd(p - m, full_matrices=False)
        inl = np.abs((xy - m) @ vt[1]) <= tol
    return inl


def print_edge_filter(spec, margin_mm: float):
    """A ``keep_on_board`` function that drops line points within ``margin_mm`` of a printed
    edge of the target (board frame): where the laser crosses a black/white edge obliquely the
    reflectance step shifts the line's intensity centre (0.04 mm RMS on the simulator, against
    0.004 mm away from the edges). Chessboard / ChArUco: the square grid (ChArUco markers are
    avoided by keeping only black squares); circle grids: the dot outlines."""
    kind = spec.kind

    def keep(xy: np.ndarray, T_cam_board: np.ndarray) -> np.ndarray:
        x, y = xy[:, 0], xy[:, 1]
        if kind in ("chessboard", "charuco"):
            s = float(spec.square_mm)
            fx = np.abs(((x + s / 2) % s) - s / 2)
            fy = np.abs(((y + s / 2) % s) - s / 2)
            ok = np.minimum(fx, fy) > margin_mm
            if kind == "charuco":
                i, j = np.floor(x / s).astype(int), np.floor(y / s).astype(int)
                ok &= ((i + j) & 1) == 0  # black squares (no marker)
            return ok
        p = spec.object_points()[:, :2]
        r = spec.dot_diameter_mm / 2
        d = np.sqrt(((xy[:, None, :] - p[None, :, :]) ** 2).sum(axis=2)).min(axis=1)
        return np.abs(d - r) > margin_mm

    return keep


# =========================================================================== fit
@dataclass
class PlaneFit:
    """Result of a light-plane fit.

    Attributes:
        plane: the fitted plane (camera frame).
        rms_mm, max_mm: point-to-plane residuals of the inliers (mm).
        rms_all_mm: RMS over all points, outliers included (mm).
        n_points, n_inliers: pooled points and those kept by the robust fit.
        per_pose: per pose {"name", "n_points", "n_inliers", "rms_mm", "max_mm"}.
        spread_mm: (length, spread) of the pooled points: RMS extent along the main direction
            and across it within the plane (mm). A small spread means the lines are nearly
            collinear (the plane's rotation about them is poorly fixed).
        board_angle_range_deg: the largest angle between two board normals.
        warnings: messages for the technician (alike poses, two poses only, outliers, grazing view).
        triangulation_deg: median angle between the lines of sight and the plane.
        rejected: poses left out because most of their points did not fit (name -> reason).
        inliers: (n_points,) bool; points: (n_points, 3) mm; pose_index: (n_points,) int.
    """

    plane: LightPlane
    rms_mm: float
    max_mm: float
    rms_all_mm: float
    n_points: int
    n_inliers: int
    per_pose: list[dict]
    spread_mm: tuple[float, float]
    board_angle_range_deg: float
    warnings: list[str] = field(default_factory=list)
    inliers: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    pose_index: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    triangulation_deg: float = float("nan")
    #: poses left out of the fit (their line does not lie on the plane of the others): name -> reason
    rejected: dict = field(default_factory=dict)


def check_pose_set(observations: list[PoseObservation]) -> tuple[tuple[float, float], float, list[str]]:
    """Degeneracy check of a pose set. Returns ((length, spread) mm, board angle range deg, warnings).

    Raises CalibrationError when fewer than two poses have points or the lines are collinear.
    """
    usable = [o for o in observations if o.n_points >= 3]
    if len(usable) < MIN_POSES:
        raise CalibrationError(
            f"Only {len(usable)} board pose(s) with the laser line on the board; at least {MIN_POSES} are "
            "needed (3 or more, at different tilts and distances, are recommended).")
    pts = np.vstack([o.points_cam for o in usable])
    c = pts.mean(axis=0)
    s = np.linalg.svd(pts - c, compute_uv=False) / np.sqrt(len(pts))
    length, spread = float(s[0]), float(s[1])
    normals = np.array([o.board_normal for o in usable])
    cosang = np.clip(np.abs(normals @ normals.T), 0, 1)
    angle_range = float(np.degrees(np.arccos(cosang.min())))
    if spread < MIN_SPREAD_MM or spread < MIN_SPREAD_RATIO * length:
        raise CalibrationError(
            f"The poses are too alike to fix the light plane: the laser lines of all {len(usable)} poses lie "
            f"almost on one line (spread {spread:.2f} mm across a length of {length:.1f} mm). Tilt the board "
            "differently or move it closer to / further from the camera between poses.")
    warnings = []
    if spread < WARN_SPREAD_RATIO * length:
        warnings.append(
            f"The laser lines are close together (spread {spread:.1f} mm for a length of {length:.1f} mm): the "
            "plane's tilt is poorly fixed. Add poses with the board closer to or further from the camera.")
    if angle_range < WARN_PARALLEL_DEG:
        warnings.append(
            f"All board poses are nearly parallel (largest angle between them {angle_range:.1f} deg): tilt the "
            "board between poses so that an error in one board's depth cannot tilt the plane.")
    if len(usable) < 3:
        warnings.append("Only two poses: the fit has no redundancy against a bad pose. Add at least one more.")
    return (length, spread), angle_range, warnings


def _lmeds_plane(pts: np.ndarray, groups: np.ndarray, rng: np.random.Generator, n_trials: int,
                 max_score_points: int = 4000) -> np.ndarray:
    """Least-median-of-squares plane (n, d) from random triples drawn from different poses."""
    n = len(pts)
    score_idx = rng.choice(n, size=min(n, max_score_points), replace=False)
    P = pts[score_idx]
    best, best_med = None, np.inf
    ug, starts, sizes = np.unique(groups, return_index=True, return_counts=True)  # groups are contiguous
    for start in range(0, n_trials, 256):
        m = min(256, n_trials - start)
        if len(ug) >= 2:
            # two points from one pose (a line) and one from another: well-conditioned triples
            g1 = rng.integers(0, len(ug), m)
            g2 = (g1 + rng.integers(1, len(ug), m)) % len(ug)
            i = starts[g1] + (rng.random(m) * sizes[g1]).astype(int)
            j = starts[g1] + (rng.random(m) * sizes[g1]).astype(int)
            k = starts[g2] + (rng.random(m) * sizes[g2]).astype(int)
        else:
            i, j, k = rng.integers(0, n, (3, m))
        a, b, c = pts[i], pts[j], pts[k]
        nrm = np.cross(b - a, c - a)
        ln = np.linalg.norm(nrm, axis=1)
        ok = ln > 1e-9
        if not ok.any():
            continue
        nrm = nrm[ok] / ln[ok, None]
        d = np.sum(nrm * a[ok], axis=1)
        res = np.abs(P @ nrm.T - d[None, :])
        med = np.median(res, axis=0)
        t = int(np.argmin(med))
        if med[t] < best_med:
            best_med = float(med[t])
            best = np.concatenate([nrm[t], [d[t]]])
    if best is None:
        raise CalibrationError("The light-plane points are degenerate (all on one line).")
    return best


def fit_light_plane(
    observations: list[PoseObservation],
    seed: int = 0,
    n_trials: int = 1024,
    progress: Progress | None = None,
) -> PlaneFit:
    """Robust least-squares light plane from board poses (see the module docstring).

    A pose of which fewer than MIN_POSE_INLIER_FRACTION of the points fit the plane is left out
    and the plane refitted without it (``PlaneFit.rejected`` names it, with a warning): its "line"
    is not the laser (board texture, another light) or the board moved between its two images.
    Raises CalibrationError for too few poses or a degenerate pose set.
    """
    fit = _fit_light_plane(observations, seed, n_trials, progress)
    usable = [o for o in observations if o.n_points >= 3]
    bad = [k for k, p in enumerate(fit.per_pose) if p["n_inliers"] < MIN_POSE_INLIER_FRACTION * p["n_points"]]
    if not bad or len(usable) - len(bad) < MIN_POSES:
        return fit
    rejected = {}
    for k in bad:
        p = fit.per_pose[k]
        rejected[p["name"]] = (
            f"{p['name']}: only {p['n_inliers']} of {p['n_points']} line points lie on the light plane of the other "
            "poses, so this is not the laser line (board texture, another light) or the board moved between the "
            "laser-off and laser-on images; the pose was left out")
    keep = [o for k, o in enumerate(usable) if k not in set(bad)]
    fit2 = _fit_light_plane(keep, seed, n_trials, progress)
    fit2.rejected = rejected
    fit2.warnings[:0] = list(rejected.values())
    return fit2


def _fit_light_plane(observations: list[PoseObservation], seed: int, n_trials: int,
                     progress: Progress | None) -> PlaneFit:
    report(progress, 0.0, "checking the pose set")
    spread, angle_range, warnings = check_pose_set(observations)
    usable = [o for o in observations if o.n_points >= 3]
    pts = np.vstack([o.points_cam for o in usable])
    groups = np.concatenate([np.full(o.n_points, k) for k, o in enumerate(usable)])
    rng = np.random.default_rng(seed)
    report(progress, 0.1, "robust fit (least median of squares)")
    nd = _lmeds_plane(pts, groups, rng, n_trials)
    res = np.abs(pts @ nd[:3] - nd[3])
    # robust scale from the median residual (Rousseeuw & Leroy); gross outliers beyond 4 sigma
    # (a pose whose line sits slightly off is not an outlier: its points are kept)
    sigma = 1.4826 * (1 + 5.0 / max(len(pts) - 3, 1)) * np.median(res)
    thr = max(4.0 * sigma, 1e-6)
    inl = res <= thr
    report(progress, 0.6, "least-squares refit")
    plane = None
    for _ in range(3):  # refit and re-select a few times (converges at once on clean data)
        plane, _s = LightPlane.from_points(pts[inl])
        r = np.abs(plane.signed_distance(pts))
        sigma = 1.4826 * np.median(r[inl]) if inl.sum() > 3 else sigma
        new = r <= max(4.0 * 1.4826 * np.median(r), 3.0 * np.sqrt(np.mean(r[inl] ** 2)), 1e-6)
        if np.array_equal(new, inl):
            break
        inl = new
    r = plane.signed_distance(pts)
    mpp = np.array([o.mm_per_px for o in usable], float)
    if np.isfinite(mpp).any():
        rms_px = float(np.sqrt(np.mean(r[inl] ** 2)) / np.nanmedian(mpp))
        if rms_px > MAX_RMS_PX:
            raise CalibrationError(
                f"The line points of the {len(usable)} poses do not lie on one plane (RMS {np.sqrt(np.mean(r[inl]**2)):.3f} mm, "
                f"about {rms_px:.0f} px): some 'lines' are not the laser (board texture, reflections, another light) "
                "or the board moved between the laser-off and laser-on images. Check the images; nothing was saved.")
    per_pose = []
    for k, o in enumerate(usable):
        sel = groups == k
        ri = r[sel & inl]
        per_pose.append({"name": o.name, "n_points": int(sel.sum()), "n_inliers": int((sel & inl).sum()),
                         "rms_mm": float(np.sqrt(np.mean(ri**2))) if ri.size else float("nan"),
                         "max_mm": float(np.abs(ri).max()) if ri.size else float("nan")})
    tri = triangulation_angle_deg(plane, pts[inl])
    if tri < WARN_TRIANGULATION_DEG:
        warnings.append(
            f"The camera sees the light plane at a grazing angle ({tri:.1f} deg between its lines of sight and "
            "the plane): the plane fits, but depth along the line will be poorly resolved. Mount the laser further "
            "from the camera (30-60 deg is usual for profile sensors).")
    n_out = int((~inl).sum())
    if n_out > 0.1 * len(pts):
        warnings.append(f"{n_out} of {len(pts)} line points ({100 * n_out / len(pts):.0f} %) did not fit the plane "
                        "(reflections, board edges or a moved board); check the per-pose residuals.")
    report(progress, 1.0, "done")
    return PlaneFit(plane, float(np.sqrt(np.mean(r[inl] ** 2))), float(np.abs(r[inl]).max()),
                    float(np.sqrt(np.mean(r**2))), int(len(pts)), int(inl.sum()), per_pose, spread, angle_range,
                    warnings, inl, pts, groups, tri)


def triangulation_angle_deg(plane: LightPlane, points_cam: np.ndarray) -> float:
    """Median angle (deg) between the camera's lines of sight to ``points_cam`` and the plane."""
    p = np.asarray(points_cam, float).reshape(-1, 3)
    if len(p) == 0:
        return float("nan")
    r = p / np.linalg.norm(p, axis=1, keepdims=True)
    return float(np.degrees(np.arcsin(np.clip(np.median(np.abs(r @ plane.normal)), 0, 1))))


# =========================================================================== one view
def observe_view(
    camera: CameraModel,
    spec,
    laser_image: np.ndarray,
    board_image: np.ndarray | None = None,
    name: str = "",
    stripe_params=None,
    inset_mm: float = 0.0,
) -> tuple[PoseObservation, object]:
    """Detect the target, find the stripe and build the PoseObservation of one view.

    ``board_image`` is the laser-off image of a pair (None for a single image that shows both).
    Returns (observation, detection). Raises InputError (image size), CalibrationError (target
    not found, no stripe, stripe not on the board).
    """
    from core.calib.detect import detect_target
    from core.laser.stripe import extract_stripe

    h, w = laser_image.shape[:2]
    camera.check_size((w, h), what=f"image {name}" if name else "image")
    det = detect_target(board_image if board_image is not None else laser_image, spec, name=name, diagnose=True)
    if not det.found:
        raise CalibrationError(f"{name}: the target ({spec.label()}) was not found: {det.message or 'not detected'}")
    params = stripe_params or calibration_stripe_params()
    sp = extract_stripe(stripe_image_for(board_image, laser_image), params)
    ip, op = det.image_points, det.object_points
    if board_image is None and len(sp) and len(ip) > 8:
        # one image for both: the line pulls the target points it passes through; leave them out
        # (near the detected points, and near the straight line through them: the line is not
        # detected everywhere - dark squares, printed edges - but it pulls the corners there too)
        spacing = _point_spacing_px(ip)
        r = max(4.0, 0.35 * spacing)
        d = np.minimum(_nearest_distance(ip, sp.uv), _distance_to_image_line_px(camera, ip, sp.uv))
        keep = d > r
        if keep.sum() >= max(6, len(ip) // 3):
            ip, op = ip[keep], op[keep]
    width_px = float(np.median(sp.width_px)) if len(sp) else 2.0
    sigma_px = float(sp.meta.get("sigma_px", 2.0)) if len(sp) else 2.0
    T0, _ = board_pose(camera, ip, op)
    mm_per_px = float(T0[2, 3]) / camera.fx
    margin = 2.5 * float(np.hypot(width_px, sigma_px)) * mm_per_px
    obs = observe_pose(camera, name, ip, op, pattern_region_mm(spec), sp.uv, inset_mm,
                       keep_on_board=print_edge_filter(spec, margin))
    obs.orientation_ambiguous = bool(getattr(det, "orientation_ambiguous", False))
    return obs, det


def calibration_stripe_params(**overrides):
    """Stripe detector settings for light-plane views: automatic orientation, lines up to
    CALIB_MAX_WIDTH_PX wide (the line on an oblique board near the camera is broad)."""
    from core.laser.stripe import StripeParams

    kw = {"orientation": "auto", "max_width_px": CALIB_MAX_WIDTH_PX}
    kw.update(overrides)
    return StripeParams(**kw).validated()


def _distance_to_image_line_px(camera: CameraModel, pts_px: np.ndarray, line_px: np.ndarray) -> np.ndarray:
    """Approximate distance (px) of image points to the straight line (in undistorted image
    coordinates: the laser sheet meets the flat board in a straight 3-D line) through the points
    ``line_px``; inf when those do not form a line."""
    if len(line_px) < MIN_POINTS_PER_POSE:
        return np.full(len(pts_px), np.inf)
    q = camera.normalize(line_px) * camera.fx
    inl = straight_line_inliers(q, LINE_TOL_PX)
    if inl.sum() < MIN_POINTS_PER_POSE:
        return np.full(len(pts_px), np.inf)
    m = q[inl].mean(axis=0)
    _u, _s, vt = np.linalg.svd(q[inl] - m, full_matrices=False)
    return np.abs((camera.normalize(pts_px) * camera.fx - m) @ vt[1])


def _point_spacing_px(pts: np.ndarray) -> float:
    d = np.sqrt(((pts[:, None, :] - pts[None, :, :]) ** 2).sum(axis=2))
    np.fill_diagonal(d, np.inf)
    return float(np.median(d.min(axis=1)))


def _nearest_distance(a: np.ndarray, b: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """Distance from each point of a (N, 2) to the nearest point of b (M, 2)."""
    out = np.full(len(a), np.inf)
    for s0 in range(0, len(b), chunk):
        bb = b[s0: s0 + chunk]
        d = np.sqrt(((a[:, None, :] - bb[None, :, :]) ** 2).sum(axis=2)).min(axis=1)
        out = np.minimum(out, d)
    return out


def stripe_image_for(board_image: np.ndarray | None, laser_image: np.ndarray) -> np.ndarray:
    """The image to find the stripe in: laser-on minus laser-off (clipped at 0) when a pair
    is given (removes the board's pattern), else the laser image itself."""
    if board_image is None or board_image is laser_image:
        return laser_image
    if board_image.shape != laser_image.shape:
        raise InputError(
            f"The laser-off image is {board_image.shape[1]}x{board_image.shape[0]} px but the laser-on image is "
            f"{laser_image.shape[1]}x{laser_image.shape[0]} px; a pair must come from the same camera.")
    return cv2.subtract(laser_image, board_image)


def pattern_region_mm(spec) -> tuple[float, float, float, float]:
    """Region of a target (board frame, mm) where the laser line lies on the printed, flat
    pattern: the pattern extent (squares / dot field) of a ``calibration_targets.spec.TargetSpec``."""
    return tuple(float(v) for v in spec.pattern_extent_mm())  # type: ignore[return-value]


def T_to_list(T: np.ndarray) -> list:
    return np.asarray(T, float).tolist()


def relative_pose_deg_mm(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """(rotation angle deg, translation mm) between two poses."""
    D = invert_T(T_a) @ T_b
    ang = float(np.degrees(np.arccos(np.clip((np.trace(D[:3, :3]) - 1) / 2, -1, 1))))
    return ang, float(np.linalg.norm(D[:3, 3]))
