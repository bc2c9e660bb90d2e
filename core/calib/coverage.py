"""Where the board has been seen, how it was tilted, what to do next, and when to auto-capture.

- ``CoverageMap``: a grid over the image counting the views whose board covered each cell, the
  tilt of every view, and plain hints ("cover the top-right corner", "tilt the board left",
  "bring the board closer" until one view's board covers half the image).
- ``estimate_board_pose`` / ``guess_focal_px``: board pose of one view without a calibration
  (focal length guessed from all views' homographies with Zhang's constraints), used for tilt
  hints and for the fronto-parallel degeneracy check.
- ``AutoCapture``: still-board auto-capture. Feed it the live detection of every frame; it
  says "capture" once the board has been still for ``still_s`` and the view adds coverage.

Tilt convention (what the technician sees on screen): "left edge farther away" = the board's
normal (board +z, pointing away from the camera) has a positive camera-x component. The camera
frame has x to the image right and y down.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

ZONE_NAMES = (
    ("top-left", "top", "top-right"),
    ("left", "centre", "right"),
    ("bottom-left", "bottom", "bottom-right"),
)
#: A view counts as tilted in a direction when its tilt component reaches this (deg).
TILT_BIN_DEG = 15.0
#: Views the hints ask for before they say "solve".
RECOMMENDED_VIEWS = 15
#: The hints ask for a closer board until one view's board covers this share of the image.
FILL_HINT_FRACTION = 0.5


# =========================================================================== poses without K
def _normalised_homography(obj: np.ndarray, img: np.ndarray, size: tuple[int, int]) -> np.ndarray | None:
    """Homography board (mm) -> image coordinates centred on the image and scaled by 1/max(w, h)."""
    w, h = size
    s = 1.0 / max(w, h)
    uv = (np.asarray(img, float) - [(w - 1) / 2, (h - 1) / 2]) * s
    xy = np.asarray(obj, float)[:, :2]
    if len(xy) < 4:
        return None
    H, _ = cv2.findHomography(xy, uv, 0)
    return H


def guess_focal_px(views: list[tuple[np.ndarray, np.ndarray]], size: tuple[int, int]) -> float | None:
    """Focal length (px) from the views' homographies (principal point at the image centre,
    square pixels, no distortion); None when the views do not determine it (all boards
    parallel to the image, e.g. fronto-parallel).

    ``views``: list of (object_points (N, 3) mm, image_points (N, 2) px).
    Zhang's constraints with omega = diag(1/f^2, 1/f^2, 1) are linear in w = 1/f^2.
    """
    a_all, b_all = [], []
    for obj, img in views:
        H = _normalised_homography(obj, img, size)
        if H is None:
            continue
        h1, h2 = H[:, 0], H[:, 1]
        n = np.linalg.norm(h1[:2]) * np.linalg.norm(h2[:2])
        a_all += [(h1[0] * h2[0] + h1[1] * h2[1]) / n, (h1[0] ** 2 + h1[1] ** 2 - h2[0] ** 2 - h2[1] ** 2) / n]
        b_all += [h1[2] * h2[2] / n, (h1[2] ** 2 - h2[2] ** 2) / n]
    if not a_all:
        return None
    a, b = np.array(a_all), np.array(b_all)
    # Information about w: the projective terms b must be non-negligible.
    if np.sqrt(np.mean(b * b)) < 1e-9:
        return None
    den = float(a @ a)
    if den <= 0:
        return None
    w_est = -float(a @ b) / den
    if not w_est > 0:
        return None
    f_norm = 1.0 / np.sqrt(w_est)
    f_px = f_norm * max(size)
    if not 0.1 * max(size) < f_px < 50 * max(size):
        return None
    return float(f_px)


def nominal_K(size: tuple[int, int], focal_px: float | None = None) -> np.ndarray:
    """Camera matrix with the principal point at the image centre (focal default: 1.2 x width)."""
    w, h = size
    f = focal_px if focal_px else 1.2 * max(w, h)
    return np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]], float)


def estimate_board_pose(
    object_points: np.ndarray, image_points: np.ndarray, K: np.ndarray, dist: np.ndarray | None = None
) -> np.ndarray | None:
    """T_cam_board (4x4, mm) of one view by solvePnP, or None when it fails."""
    obj = np.asarray(object_points, np.float64).reshape(-1, 3)
    img = np.asarray(image_points, np.float64).reshape(-1, 2)
    if len(obj) < 4:
        return None
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, np.zeros(5) if dist is None else dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, np.zeros(5) if dist is None else dist)
        if not ok:
            return None
    R, _ = cv2.Rodrigues(rvec)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, tvec.ravel()
    return T


def tilt_of(T_cam_board: np.ndarray) -> tuple[float, float, float]:
    """(tilt_deg, tilt_x_deg, tilt_y_deg) of a board pose.

    tilt_deg: angle between the board normal and the optical axis. tilt_x_deg > 0: the left
    edge is farther away; tilt_y_deg > 0: the top edge is farther away.
    """
    n = np.asarray(T_cam_board, float)[:3, 2]
    if n[2] < 0:
        n = -n  # the board seen from behind (mirrored order): same plane
    tilt = float(np.degrees(np.arccos(np.clip(n[2], -1, 1))))
    return tilt, float(np.degrees(np.arcsin(np.clip(n[0], -1, 1)))), float(np.degrees(np.arcsin(np.clip(n[1], -1, 1))))


# =========================================================================== coverage map
@dataclass
class ViewCoverage:
    """What one view contributed: the cells its board covered and its tilt (deg)."""

    cells: np.ndarray          # (rows, cols) bool
    tilt_deg: float
    tilt_x_deg: float
    tilt_y_deg: float
    points_px: np.ndarray      # (N, 2)
    ids: np.ndarray            # (N,)


@dataclass
class CoverageMap:
    """Coverage of the image by the board over the captured views.

    Attributes:
        image_size: (w, h) px.
        grid: (cols, rows) of cells.
        K, dist: the camera used for tilt estimates; None: guessed from the views.
    """

    image_size: tuple[int, int]
    grid: tuple[int, int] = (12, 10)
    K: np.ndarray | None = None
    dist: np.ndarray | None = None
    views: list[ViewCoverage] = field(default_factory=list)
    _obj: list = field(default_factory=list, repr=False)

    # ------------------------------------------------------------------ cells
    def cells_of(self, points_px: np.ndarray) -> np.ndarray:
        """(rows, cols) bool: cells inside the convex hull of the points or holding one."""
        cols, rows = self.grid
        w, h = self.image_size
        mask = np.zeros((rows, cols), np.uint8)
        p = np.asarray(points_px, float).reshape(-1, 2)
        if len(p) == 0:
            return mask.astype(bool)
        g = np.column_stack([p[:, 0] / w * cols, p[:, 1] / h * rows])
        if len(g) >= 3:
            # Sample the hull at 4x the cell resolution, then a cell counts when a quarter is in.
            s = 4
            hull = cv2.convexHull((g * s).astype(np.float32)).reshape(-1, 2)
            fine = np.zeros((rows * s, cols * s), np.uint8)
            cv2.fillConvexPoly(fine, np.round(hull - 0.5).astype(np.int32), 1)
            frac = fine.reshape(rows, s, cols, s).mean(axis=(1, 3))
            mask |= (frac >= 0.25).astype(np.uint8)
        ci = np.clip(g[:, 0].astype(int), 0, cols - 1)
        ri = np.clip(g[:, 1].astype(int), 0, rows - 1)
        mask[ri, ci] = 1
        return mask.astype(bool)

    @property
    def counts(self) -> np.ndarray:
        """(rows, cols) number of views covering each cell."""
        cols, rows = self.grid
        c = np.zeros((rows, cols), int)
        for v in self.views:
            c += v.cells
        return c

    @property
    def covered(self) -> np.ndarray:
        return self.counts > 0

    def fraction_covered(self) -> float:
        return float(self.covered.mean())

    def zone_fractions(self) -> np.ndarray:
        """(3, 3) fraction of covered cells in each zone (ZONE_NAMES layout)."""
        cov = self.covered
        rows, cols = cov.shape
        rb = np.linspace(0, rows, 4).round().astype(int)
        cb = np.linspace(0, cols, 4).round().astype(int)
        z = np.zeros((3, 3))
        for i in range(3):
            for j in range(3):
                z[i, j] = cov[rb[i]:rb[i + 1], cb[j]:cb[j + 1]].mean()
        return z

    # ------------------------------------------------------------------ tilts
    def _K_for_tilt(self) -> np.ndarray:
        if self.K is not None:
            return self.K
        f = guess_focal_px(self._obj, self.image_size) if len(self._obj) >= 2 else None
        return nominal_K(self.image_size, f)

    def view_tilt(self, object_points: np.ndarray, image_points: np.ndarray) -> tuple[float, float, float]:
        T = estimate_board_pose(object_points, image_points, self._K_for_tilt(), self.dist)
        return tilt_of(T) if T is not None else (0.0, 0.0, 0.0)

    def tilt_bins(self) -> dict[str, bool]:
        """Which tilt directions (edge farther away) have a view of >= TILT_BIN_DEG."""
        out = {"left": False, "right": False, "top": False, "bottom": False}
        for v in self.views:
            out["left"] |= v.tilt_x_deg >= TILT_BIN_DEG
            out["right"] |= v.tilt_x_deg <= -TILT_BIN_DEG
            out["top"] |= v.tilt_y_deg >= TILT_BIN_DEG
            out["bottom"] |= v.tilt_y_deg <= -TILT_BIN_DEG
        return out

    # ------------------------------------------------------------------ views
    def add_view(self, image_points: np.ndarray, object_points: np.ndarray, ids: np.ndarray | None = None) -> ViewCoverage:
        """Record a captured view; returns its contribution."""
        pts = np.asarray(image_points, float).reshape(-1, 2)
        obj = np.asarray(object_points, float).reshape(-1, 3)
        self._obj.append((obj, pts))
        tilt = self.view_tilt(obj, pts)
        v = ViewCoverage(self.cells_of(pts), *tilt, pts, np.arange(len(pts)) if ids is None else np.asarray(ids))
        self.views.append(v)
        # Tilts of earlier views improve as the focal guess improves.
        if self.K is None and len(self.views) in (2, 3, 5, 8, 12):
            self._retilt()
        return v

    def remove_view(self, index: int) -> None:
        del self.views[index]
        del self._obj[index]
        if self.K is None:
            self._retilt()

    def clear(self) -> None:
        self.views.clear()
        self._obj.clear()

    def _retilt(self) -> None:
        K = self._K_for_tilt()
        for v, (obj, pts) in zip(self.views, self._obj):
            T = estimate_board_pose(obj, pts, K, self.dist)
            if T is not None:
                v.tilt_deg, v.tilt_x_deg, v.tilt_y_deg = tilt_of(T)

    def gain_of(self, image_points: np.ndarray, object_points: np.ndarray) -> dict:
        """What a candidate view would add: new cells, new tilt bins, distance to known views."""
        pts = np.asarray(image_points, float).reshape(-1, 2)
        cells = self.cells_of(pts)
        new_cells = int((cells & ~self.covered).sum())
        tilt, tx, ty = self.view_tilt(object_points, pts)
        bins = self.tilt_bins()
        new_bins = [name for name, hit in (("left", tx >= TILT_BIN_DEG), ("right", tx <= -TILT_BIN_DEG),
                                            ("top", ty >= TILT_BIN_DEG), ("bottom", ty <= -TILT_BIN_DEG))
                    if hit and not bins[name]]
        diag = float(np.hypot(*self.image_size))
        novelty = 1.0
        for v in self.views:
            if len(v.points_px) == len(pts):
                d = float(np.linalg.norm(v.points_px - pts, axis=1).mean()) / diag
                # Tilt differences count as novelty too (0.1 per 10 deg).
                d = max(d, np.hypot(v.tilt_x_deg - tx, v.tilt_y_deg - ty) / 100.0)
                novelty = min(novelty, d)
        return {"new_cells": new_cells, "new_tilt_bins": new_bins, "novelty": novelty, "tilt_deg": tilt}

    # ------------------------------------------------------------------ hints
    def hints(self, recommended_views: int = RECOMMENDED_VIEWS) -> list[str]:
        """Plain instructions, most useful first; the last one says when to solve."""
        n = len(self.views)
        if n == 0:
            return ["Hold the board in front of the camera so that the whole board is visible."]
        out: list[str] = []
        zones = self.zone_fractions()
        order = [(0, 2), (0, 0), (2, 0), (2, 2), (0, 1), (1, 0), (1, 2), (2, 1), (1, 1)]  # corners first
        missing = [(zones[i, j], i, j) for i, j in order if zones[i, j] < 0.5]
        for frac, i, j in missing:
            name = ZONE_NAMES[i][j]
            where = f"the {name} corner" if "-" in name else ("the centre" if name == "centre" else f"the {name} edge")
            out.append(f"Cover {where} of the image with the board.")
        bins = self.tilt_bins()
        tips = {
            "left": "Tilt the board left (left edge farther away).",
            "right": "Tilt the board right (right edge farther away).",
            "top": "Tilt the board back (top edge farther away).",
            "bottom": "Tilt the board forward (bottom edge farther away).",
        }
        out += [tips[k] for k in ("left", "right", "top", "bottom") if not bins[k]]
        if max(float(v.cells.mean()) for v in self.views) < FILL_HINT_FRACTION:
            out.append("Bring the board closer so that it fills most of the image in some views (tilted as well): "
                       "a board that fills the field pins down the principal point, above all with narrow lenses.")
        if n < recommended_views:
            more = recommended_views - n
            out.append(f"Capture {more} more view{'s' if more != 1 else ''}: move the board to new places and angles.")
        if not out:
            out.append(f"Coverage is good ({n} views, {self.fraction_covered():.0%} of the image): press Solve.")
        elif n >= 3:
            out.append(f"{n} views so far: you can Solve now, more coverage makes it better.")
        return out


# =========================================================================== auto-capture
@dataclass
class CaptureDecision:
    """Result of ``AutoCapture.update`` for one frame.

    state: "no board", "moving", "settling", "captured" (already taken, move on), "redundant"
    (still but adds nothing), or "capture" (take this frame now).
    """

    capture: bool
    state: str
    still_s: float
    message: str


@dataclass
class AutoCapture:
    """Still-board auto-capture (pure logic, no timers: pass each frame's time).

    A frame triggers a capture when the board's points moved less than ``still_px`` per frame
    for at least ``still_s`` seconds, and the view adds coverage (new cells, a new tilt
    direction, or a pose at least ``min_novelty`` (fraction of the image diagonal) from every
    captured view). After a capture it re-arms only once the board moved by ``rearm_frac`` of
    the diagonal on average, or one of its points by twice that, or its tilt changed by
    ``rearm_tilt_deg`` (a board that fills the image and is tilted in place moves little).
    """

    coverage: CoverageMap
    still_px: float | None = None
    still_s: float = 0.6
    min_novelty: float = 0.06
    rearm_frac: float = 0.03
    rearm_tilt_deg: float = 10.0
    _prev: np.ndarray | None = None
    _still_since: float | None = None
    _captured_at: np.ndarray | None = None
    _captured_tilt: tuple[float, float] | None = None

    def _threshold(self) -> float:
        if self.still_px is not None:
            return self.still_px
        return max(1.0, 0.0015 * float(np.hypot(*self.coverage.image_size)))

    def reset(self) -> None:
        self._prev = None
        self._still_since = None
        self._captured_at = None
        self._captured_tilt = None

    def update(self, image_points: np.ndarray | None, object_points: np.ndarray | None, t_s: float) -> CaptureDecision:
        """Feed one frame's detection (None when no board) and its time (s)."""
        if image_points is None or len(image_points) == 0:
            self._prev, self._still_since = None, None
            return CaptureDecision(False, "no board", 0.0, "No board in view.")
        pts = np.asarray(image_points, float).reshape(-1, 2)
        diag = float(np.hypot(*self.coverage.image_size))
        if self._captured_at is not None:
            moved = np.linalg.norm(self._captured_at - pts, axis=1) if len(self._captured_at) == len(pts) else None
            # Moved on (armed again): shifted, or tilted in place (the board's edges moved).
            rearm = moved is None or moved.mean() > self.rearm_frac * diag or moved.max() > 2 * self.rearm_frac * diag
            if not rearm and self._captured_tilt is not None and object_points is not None:
                _t, tx, ty = self.coverage.view_tilt(object_points, pts)
                rearm = float(np.hypot(tx - self._captured_tilt[0], ty - self._captured_tilt[1])) >= self.rearm_tilt_deg
            if rearm:
                self._captured_at = None
        moving = self._prev is None or len(self._prev) != len(pts) or \
            float(np.linalg.norm(self._prev - pts, axis=1).max()) > self._threshold()
        self._prev = pts
        if moving:
            self._still_since = t_s
            return CaptureDecision(False, "moving", 0.0, "Hold the board still to capture.")
        still = t_s - (self._still_since if self._still_since is not None else t_s)
        if self._captured_at is not None:
            return CaptureDecision(False, "captured", still, "Captured. Move the board to a new place or angle.")
        if still < self.still_s:
            return CaptureDecision(False, "settling", still, "Hold still...")
        gain = self.coverage.gain_of(pts, object_points)
        if not self.coverage.views or gain["new_cells"] > 0 or gain["new_tilt_bins"] or gain["novelty"] >= self.min_novelty:
            self._captured_at = pts
            self._captured_tilt = None if object_points is None else self.coverage.view_tilt(object_points, pts)[1:]
            return CaptureDecision(True, "capture", still, "Captured.")
        return CaptureDecision(False, "redundant", still,
                               "This view is like one already captured: move or tilt the board.")
