"""Simulated calibration targets: printed boards rendered through the camera, with ground truth.

- ``target_albedo(spec)``: reflectance of the printed sheet in the board frame (mm); NaN off the
  sheet so the background shows. Chessboard squares and circles are analytic and area-filtered over each sample's footprint;
  ChArUco markers come from ``cv2.aruco.generateImageMarker`` at one texel per bit, so their bit
  edges are exact too.
- ``render_board(camera, T_cam_board, spec, ...)``: a sensor image (uint8) and its truth, with
  ``truth["corners_px"]`` the exact projections of ``spec.object_points()`` (distortion included).
- ``random_board_poses(...)``: poses that keep the whole pattern in view.
- ``calibration_poses(...)``: a designed pose set for calibration (the board filling the field
  at several distances, tilted 20-55 deg about both image axes and the diagonals in turn);
  about twice as good a principal point as random poses (see ``calibration_poses``).
- scene ``board`` (and ``board_charuco``, ``board_acircles``): a board held by a hand, moving
  slowly between designed poses and pausing at each, for the wizard's still-board auto-capture.

Frames: board frame as in ``calibration_targets.spec`` (origin at the first inner corner, x
along cols, y along rows, +z into the board); ``T_cam_board`` maps board points to the camera
frame (mm). A fronto-parallel board facing the camera has ``T_cam_board[:3, :3] = I``.

Truth caveat for circle grids: ``corners_px`` are projected circle *centres*; the centroid of a
projected circle is biased from it by perspective (a known property of circle targets).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Callable

import cv2
import numpy as np

from calibration_targets.spec import TargetSpec, find_target
from core.camera import CameraModel, apply_T, make_T, rot_z
from core.frame import Frame
from core.sim.render import downsample, intersect_plane
from core.sim.scenes import register_scene
from core.sim.sensor import expose

BLACK_ALBEDO = 0.05
WHITE_ALBEDO = 0.90
SKIN_ALBEDO = 0.42

DEFAULT_SIM_TARGET = "chessboard_9x6_7mm"


# ============================================================================ albedo
def target_albedo(
    spec: TargetSpec,
    black: float = BLACK_ALBEDO,
    white: float = WHITE_ALBEDO,
    hand: bool = False,
) -> Callable[..., np.ndarray]:
    """Reflectance function ``fn(x_mm, y_mm, wx_mm=None, wy_mm=None) -> albedo`` of the printed
    target (board frame).

    The pattern is surrounded by a white margin of ``spec.quiet_mm``; outside the sheet the
    function returns NaN (background shows), except where ``hand`` adds a hand holding the
    bottom edge of the sheet (it covers part of the bottom margin, never the pattern).

    ``wx_mm, wy_mm`` (optional, scalars or arrays like x): the footprint of each sample on the
    board. When given, chessboard squares and circles are box-filtered analytically over that
    footprint (exact area integration for edges along the board axes), so edges fall at their
    true sub-sample position instead of being quantised to the sample grid. Without them the
    pattern is point-sampled (hard edges).
    """
    sx0, sy0, sx1, sy1 = spec.sheet_extent_mm()
    px0, py0, px1, py1 = spec.pattern_extent_mm()

    if spec.kind == "chessboard":
        pattern = _chess_fn(spec, black, white)
    elif spec.kind == "charuco":
        pattern = _charuco_fn(spec, black, white)
    else:
        pattern = _circles_fn(spec, black, white)

    hand_fn = _hand_fn(spec) if hand else None

    def albedo(x: np.ndarray, y: np.ndarray, wx: Any = None, wy: Any = None) -> np.ndarray:
        x = np.asarray(x, np.float32)
        y = np.asarray(y, np.float32)
        on_sheet = (x >= sx0) & (x <= sx1) & (y >= sy0) & (y <= sy1)
        in_pattern = (x >= px0) & (x < px1) & (y >= py0) & (y < py1)
        a = np.where(on_sheet, np.float32(white), np.float32(np.nan))
        sel = np.nonzero(in_pattern)  # evaluate the pattern only where it is printed
        if sel[0].size:
            def pick(w):
                return w[sel] if isinstance(w, np.ndarray) and w.shape == x.shape else w
            a[sel] = pattern(x[sel], y[sel], pick(wx), pick(wy))
        if hand_fn is not None:
            a = np.where(hand_fn(x, y) & ~in_pattern, np.float32(SKIN_ALBEDO), a)
        return a.astype(np.float32)

    return albedo


def _box_square_wave(x: np.ndarray, s: np.float32, w: Any) -> np.ndarray:
    """Square wave q(x) = +1 on [2ks, (2k+1)s), -1 elsewhere, box-filtered over width w (mm).

    Uses the triangle wave T(x) = s - |x mod 2s - s| (the integral of q):
    q_w(x) = (T(x + w/2) - T(x - w/2)) / w; w -> 0 gives the sharp square wave.
    """
    if w is None:
        return np.where((np.floor(x / s).astype(np.int32) & 1) == 0, np.float32(1), np.float32(-1))
    w = np.maximum(np.asarray(w, np.float32), np.float32(1e-6))
    w = np.minimum(w, 2 * s)  # a wider footprint than one period averages to ~0 anyway

    two_s = np.float32(2 * s)
    inv_two_s = np.float32(1 / (2 * s))

    def tri(z):
        return s - np.abs(z - two_s * np.floor(z * inv_two_s) - s)

    return ((tri(x + w / 2) - tri(x - w / 2)) / w).astype(np.float32)


def _chess_fn(spec: TargetSpec, black: float, white: float):
    s = np.float32(spec.square_mm)
    b, wt = np.float32(black), np.float32(white)

    def fn(x, y, wx=None, wy=None):
        # q(x) q(y) = +1 where floor(x/s) + floor(y/s) is even: the black squares.
        c = _box_square_wave(x, s, wx) * _box_square_wave(y, s, wy)
        return wt + (b - wt) * (np.float32(1) + c) * np.float32(0.5)

    return fn


@lru_cache(maxsize=16)
def _charuco_tables(spec: TargetSpec) -> tuple[np.ndarray, np.ndarray]:
    """(lut (sy, sx) of marker index or -1, markers (n, P, P) uint8) in OpenCV's layout."""
    board = spec.charuco_board()
    dictionary = spec.aruco_dictionary()
    cells = dictionary.markerSize + 2  # one-bit black border
    s = spec.square_mm
    sx, sy = spec.squares
    lut = -np.ones((sy, sx), np.int32)
    ids = np.asarray(board.getIds()).ravel()
    markers = np.empty((len(ids), cells, cells), np.uint8)
    for k, (mid, corners) in enumerate(zip(ids, board.getObjPoints())):
        c = np.asarray(corners, float).reshape(4, 3)[:, :2].mean(axis=0)  # OpenCV board frame
        lut[int(c[1] // s), int(c[0] // s)] = k
        markers[k] = cv2.aruco.generateImageMarker(dictionary, int(mid), cells, borderBits=1)
    return lut, markers


def _charuco_fn(spec: TargetSpec, black: float, white: float):
    chess = _chess_fn(spec, black, white)
    lut, markers = _charuco_tables(spec)
    s = np.float32(spec.square_mm)
    m = np.float32(spec.marker_mm)
    cells = markers.shape[1]
    off = (s - m) / 2
    sy, sx = lut.shape
    levels = np.where(markers > 127, np.float32(white), np.float32(black)).astype(np.float32)

    def fn(x, y, wx=None, wy=None):
        # OpenCV's board frame has its origin at the outer corner: one square up-left of ours.
        xo, yo = x + s, y + s
        i = np.clip(np.floor(xo / s).astype(np.int32), 0, sx - 1)
        j = np.clip(np.floor(yo / s).astype(np.int32), 0, sy - 1)
        k = lut[j, i]
        lu = (xo - i * s - off) / m
        lv = (yo - j * s - off) / m
        inside = (k >= 0) & (lu >= 0) & (lu < 1) & (lv >= 0) & (lv < 1)
        cu = np.clip((lu * cells).astype(np.int32), 0, cells - 1)
        cv_ = np.clip((lv * cells).astype(np.int32), 0, cells - 1)
        marker_val = levels[np.maximum(k, 0), cv_, cu]
        return np.where(inside, marker_val, chess(x, y, wx, wy))

    return fn


def _circles_fn(spec: TargetSpec, black: float, white: float):
    sp = np.float32(spec.spacing_mm)
    rad = np.float32(spec.dot_diameter_mm / 2)
    cols, rows = spec.cols, spec.rows
    asym = spec.kind == "acircles"
    b, wt = np.float32(black), np.float32(white)

    def fn(x, y, wx=None, wy=None):
        cover = np.zeros(np.shape(x), np.float32)  # fraction of the footprint that is dot
        base = np.floor(y / sp).astype(np.int32)
        for dr in (0, 1):  # the two nearest rows hold every dot a point can lie in
            r = np.clip(base + dr, 0, rows - 1)
            shift = (r & 1).astype(np.float32) if asym else np.float32(0)
            step = np.float32(2.0) if asym else np.float32(1.0)
            c = np.clip(np.rint((x / sp - shift) / step).astype(np.int32), 0, cols - 1)
            dx = x - (c * step + shift) * sp
            dy = y - r.astype(np.float32) * sp
            dist = np.sqrt(dx * dx + dy * dy)
            if wx is None:
                f = (dist <= rad).astype(np.float32)
            else:
                # Box filter across the (locally straight) edge: width of the footprint
                # projected on the radial direction.
                inv = 1.0 / np.maximum(dist, 1e-6)
                wr = np.abs(dx * inv) * wx + np.abs(dy * inv) * wy
                f = np.clip(0.5 + (rad - dist) / np.maximum(wr, 1e-6), 0.0, 1.0)
            cover = np.maximum(cover, f)
        return wt + (b - wt) * cover

    return fn


def _hand_fn(spec: TargetSpec):
    """A hand (palm + thumb) holding the bottom edge of the sheet, in the board frame."""
    sx0, sy0, sx1, sy1 = spec.sheet_extent_mm()
    w, h = sx1 - sx0, sy1 - sy0
    xm = (sx0 + sx1) / 2
    m = spec.quiet_mm
    half_w = 0.16 * w
    top = sy1 - 0.6 * m  # the thumb reaches 60 % into the bottom margin

    def fn(x, y):
        palm = (np.abs(x - xm) <= half_w) & (y >= sy1) & (y <= sy1 + 1.2 * h)
        thumb = ((x - xm) / (0.35 * half_w)) ** 2 + ((y - sy1) / (sy1 - top + 1e-6)) ** 2 <= 1.0
        return palm | thumb

    return fn


# ============================================================================ background
@lru_cache(maxsize=4)
def _room_background(width: int, height: int, seed: int) -> np.ndarray:
    """A cluttered 'room' radiance image (H, W) float32: smooth shading, edges, some objects."""
    rng = np.random.default_rng(seed)
    small = rng.random((max(2, height // 64), max(2, width // 64))).astype(np.float32)
    img = cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC) * 0.25 + 0.08
    for _ in range(14):  # furniture: filled rectangles of random grey, some with hard edges
        x0, y0 = rng.integers(0, width), rng.integers(0, height)
        ww, hh = rng.integers(width // 20, width // 3), rng.integers(height // 20, height // 3)
        val = float(rng.uniform(0.05, 0.6))
        cv2.rectangle(img, (int(x0), int(y0)), (int(x0 + ww), int(y0 + hh)), val, -1)
    for _ in range(6):  # cables, table edges
        p0 = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        p1 = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        cv2.line(img, p0, p1, float(rng.uniform(0.0, 0.7)), int(rng.integers(1, 6)))
    img = cv2.GaussianBlur(img, (0, 0), 1.2)
    return np.clip(img, 0, 1).astype(np.float32)


def _background_image(camera: CameraModel, background: Any, supersample: int) -> Any:
    if isinstance(background, str):
        if background != "room":
            raise ValueError(f"unknown background '{background}' (use a number, 'room' or an image)")
        bg = _room_background(camera.width, camera.height, 7)
    elif isinstance(background, np.ndarray):
        bg = background.astype(np.float32)
        if bg.ndim == 3:
            bg = bg.mean(axis=2)
        if bg.max() > 1.5:
            bg = bg / 255.0
    else:
        return background
    if supersample > 1:
        bg = np.repeat(np.repeat(bg, supersample, axis=0), supersample, axis=1)
    return bg


# ============================================================================ render
def board_corners_px(camera: CameraModel, T_cam_board: np.ndarray, spec: TargetSpec) -> np.ndarray:
    """Exact (distorted) pixel positions (N, 2) of ``spec.object_points()``."""
    return camera.project(apply_T(T_cam_board, spec.object_points()))


def render_board(
    camera: CameraModel,
    T_cam_board: np.ndarray,
    spec: TargetSpec,
    rng: np.random.Generator | None = None,
    supersample: int = 2,
    read_noise_dn: float = 1.5,
    blur_sigma_px: float = 0.0,
    full_well_e: float = 10000.0,
    gain: float = 1.0,
    illumination: float = 0.8,
    light_gradient: float = 0.0,
    light_angle_rad: float = 0.0,
    vignetting: float = 0.0,
    background: float | str | np.ndarray = 0.05,
    hand: bool = False,
    color: bool = False,
    bit_depth: int = 8,
) -> tuple[np.ndarray, dict]:
    """Render the target at ``T_cam_board`` through ``camera`` and expose it on the sensor.

    Args:
        rng: noise generator; None gives a noiseless image (quantisation only).
        supersample: sub-pixel samples per axis (area anti-aliasing of the edges).
        read_noise_dn, blur_sigma_px, full_well_e, gain, bit_depth: see ``core.sim.sensor.expose``.
        illumination: radiance of white paper facing the camera (1.0 = saturation).
        light_gradient: relative illumination change across the image (0.3 = +-15 %), along
            ``light_angle_rad`` (0 = brighter to the right).
        vignetting: relative fall-off at the image corners (0.3 = corners 30 % darker).
        background: radiance off the sheet: a number, "room" (cluttered scene) or an image.
        hand: draw a hand holding the bottom margin of the sheet.
        color: return a BGR image (slightly warm light) instead of grey.

    Returns:
        (image HxW or HxWx3 uint8/uint16, truth) with truth keys ``corners_px`` (N, 2) exact
        projections of ``spec.object_points()``, ``object_points`` (N, 3) mm, ``T_cam_board``
        (4x4), ``in_view`` (all points inside the image), ``spec`` (dict), ``camera`` (dict).
    """
    T_cam_board = np.asarray(T_cam_board, float)
    bg = _background_image(camera, background, supersample)
    rad = render_target_radiance(camera, T_cam_board, target_albedo(spec, hand=hand), supersample=supersample,
                                 background=bg, illumination=illumination)
    rad = _apply_lighting(rad, light_gradient, light_angle_rad, vignetting)
    if color:
        rad = rad[..., None] * np.array([0.88, 1.0, 1.08], np.float32)  # B, G, R
    img = expose(rad, rng=rng, full_well_e=full_well_e, read_noise_dn=read_noise_dn,
                 blur_sigma_px=blur_sigma_px, gain=gain, bit_depth=bit_depth)
    corners = board_corners_px(camera, T_cam_board, spec)
    w, h = camera.size
    in_view = bool(np.all((corners[:, 0] >= 0) & (corners[:, 0] <= w - 1) & (corners[:, 1] >= 0) & (corners[:, 1] <= h - 1)))
    truth = {
        "corners_px": corners,
        "object_points": spec.object_points(),
        "T_cam_board": T_cam_board.copy(),
        "in_view": in_view,
        "spec": spec.to_dict(),
        "camera": camera.to_dict(),
    }
    return img, truth


def render_target_radiance(
    camera: CameraModel,
    T_cam_board: np.ndarray,
    albedo: Callable[..., np.ndarray],
    supersample: int = 2,
    background: Any = 0.05,
    illumination: float = 0.8,
) -> np.ndarray:
    """Like ``core.sim.render.render_plane`` (same shading), but passes each sample's footprint
    on the board (``wx_mm, wy_mm``) to ``albedo`` so that it can area-filter its edges.

    Returns the radiance image (H, W) float32.
    """
    x, y, valid = intersect_plane(camera, T_cam_board, supersample)
    wx, wy = _sample_footprint(x, y)
    a = np.asarray(albedo(x, y, wx, wy), np.float32)
    d = camera.ray_map(supersample)
    n_cam = T_cam_board[:3, 2].astype(np.float32)
    cosang = np.abs(d @ n_cam) * _inverse_ray_norm(camera, supersample)
    rad = np.float32(illumination) * a * cosang
    bg = background(x, y) if callable(background) else background
    hit = valid & np.isfinite(rad)
    rad = np.where(hit, rad, bg).astype(np.float32)
    return downsample(rad, supersample)


_INV_NORM_CACHE: dict = {}


def _inverse_ray_norm(camera: CameraModel, supersample: int) -> np.ndarray:
    """1 / |ray| of the camera's ray map (cached per camera geometry)."""
    key = (supersample, camera.K.tobytes(), camera.dist.tobytes(), camera.size)
    if key not in _INV_NORM_CACHE:
        if len(_INV_NORM_CACHE) > 4:
            _INV_NORM_CACHE.clear()
        d = camera.ray_map(supersample)
        _INV_NORM_CACHE[key] = (1.0 / np.sqrt(np.einsum("ijk,ijk->ij", d, d))).astype(np.float32)
    return _INV_NORM_CACHE[key]


def _sample_footprint(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Extent (mm) along board x and y of each sample's footprint: |dx/du| + |dx/dv| etc.

    Forward differences between neighbouring samples (the last row/column repeats); the plane
    mapping is smooth, so this is the local Jacobian of sample -> board coordinates.
    """
    def d(a: np.ndarray, axis: int) -> np.ndarray:
        g = np.abs(np.diff(a, axis=axis))
        return np.concatenate([g, np.take(g, [-1], axis=axis)], axis=axis)

    wx = d(x, 1) + d(x, 0)
    wy = d(y, 1) + d(y, 0)
    return np.nan_to_num(wx, nan=0.0, posinf=0.0), np.nan_to_num(wy, nan=0.0, posinf=0.0)


def _apply_lighting(rad: np.ndarray, gradient: float, angle: float, vignetting: float) -> np.ndarray:
    if gradient == 0 and vignetting == 0:
        return rad
    h, w = rad.shape[:2]
    u = (np.arange(w, dtype=np.float32) / max(w - 1, 1) - 0.5)[None, :]
    v = (np.arange(h, dtype=np.float32) / max(h - 1, 1) - 0.5)[:, None]
    gain = 1.0 + gradient * (np.cos(angle) * u + np.sin(angle) * v)
    if vignetting:
        r2 = (u * u + v * v) / 0.5
        gain = gain * (1.0 - vignetting * r2)
    return (rad * gain).astype(np.float32)


# ============================================================================ poses
def fronto_pose(camera: CameraModel, spec: TargetSpec, distance_mm: float,
                centre_px: tuple[float, float] | None = None) -> np.ndarray:
    """T_cam_board of a board facing the camera, its pattern centre at ``centre_px`` (default:
    the principal point) and ``distance_mm`` along the optical axis."""
    return pose_from_params(camera, spec, distance_mm, centre_px, 0.0, 0.0, 0.0)


def pose_from_params(
    camera: CameraModel,
    spec: TargetSpec,
    distance_mm: float,
    centre_px: tuple[float, float] | None,
    tilt_rad: float,
    tilt_axis_rad: float,
    roll_rad: float,
) -> np.ndarray:
    """T_cam_board from readable parameters.

    The board is rolled by ``roll_rad`` about its normal, then tilted by ``tilt_rad`` about the
    in-plane axis at angle ``tilt_axis_rad`` from the camera x axis, and placed so that the
    centre of its points lies at depth ``distance_mm`` on the ray through ``centre_px``.
    """
    if centre_px is None:
        centre_px = (camera.K[0, 2], camera.K[1, 2])
    axis = np.array([np.cos(tilt_axis_rad), np.sin(tilt_axis_rad), 0.0]) * tilt_rad
    R_tilt, _ = cv2.Rodrigues(axis.reshape(3, 1))
    R = R_tilt @ rot_z(roll_rad)
    ray = camera.rays(np.asarray(centre_px, float).reshape(1, 2))[0]
    c_cam = ray / ray[2] * distance_mm
    c_board = spec.object_points().mean(axis=0)
    return make_T(R, c_cam - R @ c_board)


def pose_in_view(camera: CameraModel, spec: TargetSpec, T_cam_board: np.ndarray, border_px: float = 8.0) -> bool:
    """True when the whole printed pattern and every point project inside the image."""
    pts = np.vstack([spec.outline_points(), spec.object_points()])
    pc = apply_T(T_cam_board, pts)
    if np.any(pc[:, 2] <= 1.0):
        return False
    uv = camera.project(pc)
    w, h = camera.size
    return bool(np.all((uv[:, 0] >= border_px) & (uv[:, 0] <= w - 1 - border_px)
                       & (uv[:, 1] >= border_px) & (uv[:, 1] <= h - 1 - border_px)))


def default_distance_range(camera: CameraModel, spec: TargetSpec, fill: tuple[float, float] = (0.35, 0.8)) -> tuple[float, float]:
    """Distances (mm) at which the pattern spans ``fill`` (fraction) of the image width, fronto-parallel."""
    x0, y0, x1, y1 = spec.pattern_extent_mm()
    size = max((x1 - x0) / camera.width, (y1 - y0) / camera.height)
    return (camera.fx * size / fill[1], camera.fx * size / fill[0])


def random_board_poses(
    camera: CameraModel,
    spec: TargetSpec,
    n: int,
    rng: np.random.Generator,
    tilt_deg: tuple[float, float] = (10.0, 45.0),
    distance_mm: tuple[float, float] | None = None,
    roll_deg: tuple[float, float] = (-25.0, 25.0),
    border_px: float = 8.0,
    max_tries: int = 20000,
) -> list[np.ndarray]:
    """``n`` random T_cam_board (4x4, mm) with the whole pattern in view.

    Tilt (angle between the board normal and the optical axis) is uniform in ``tilt_deg`` about
    a uniformly random in-plane axis; roll about the board normal is uniform in ``roll_deg``;
    the distance of the pattern centre is uniform in ``distance_mm`` (default: the pattern fills
    35-80 % of the image) and its image position is uniform over the image. Raises ValueError
    when the board cannot be placed (board too large for the view at these distances).
    """
    if distance_mm is None:
        distance_mm = default_distance_range(camera, spec)
    w, h = camera.size
    poses: list[np.ndarray] = []
    tries = 0
    while len(poses) < n:
        tries += 1
        if tries > max_tries:
            raise ValueError(
                f"could only place {len(poses)} of {n} board poses fully in view "
                f"(distance {distance_mm[0]:.0f}-{distance_mm[1]:.0f} mm, tilt {tilt_deg} deg)"
            )
        d = rng.uniform(*distance_mm)
        centre = (rng.uniform(0.1, 0.9) * (w - 1), rng.uniform(0.1, 0.9) * (h - 1))
        T = pose_from_params(
            camera, spec, d, centre,
            np.deg2rad(rng.uniform(*tilt_deg)), rng.uniform(0, 2 * np.pi), np.deg2rad(rng.uniform(*roll_deg)),
        )
        if pose_in_view(camera, spec, T, border_px):
            poses.append(T)
    return poses


def calibration_poses(
    camera: CameraModel,
    spec: TargetSpec,
    n: int,
    rng: np.random.Generator,
    tilt_deg: tuple[float, float] = (20.0, 55.0),
    fill: tuple[float, float] = (0.9, 1.2),
    centre_spread: float = 0.15,
    roll_deg: tuple[float, float] = (-5.0, 5.0),
    n_axes: int = 8,
    border_px: float = 8.0,
    max_tries: int = 40000,
) -> list[np.ndarray]:
    """``n`` T_cam_board (4x4, mm) designed for an intrinsics calibration, whole pattern in view.

    Pose k is tilted by a uniform angle in ``tilt_deg`` about an in-plane axis at a multiple of
    360 / ``n_axes`` deg (+- a quarter step) from the camera x axis, so that every ``n_axes``
    poses tilt about the image x axis, the y axis and the diagonals, both ways; consecutive
    poses take far-apart directions (0, 180, 90, 270, 45, ... deg for 8), so a hand-held
    sequence changes the view visibly from one pose to the next; its distance makes the
    pattern span ``fill`` (uniform; fraction of the image width when square-on) of the field,
    so the board fills the image at several distances (a pose that does not fit is redrawn; the
    distances are relaxed by 10 % when a pose cannot be placed after 2000 draws); its centre lies
    within ``centre_spread`` (fraction of the image size) of the image centre; roll about the
    board normal is small (``roll_deg``) so the rectangular board covers the image corners.

    Why (the solver's own 1-sigma of the principal point, ``calibrate_intrinsics`` with the
    standard model, exact projections + 0.03 px noise, mean of 6 seeds): 25 views of
    chessboard_12x9_5mm through ``CameraModel.paper_default()`` (25 mm lens, 15 deg field)
    0.72 px with these poses against 1.47 px with ``random_board_poses`` (tilt 15-50 deg,
    55-90 % fill); 15 views 0.93 against 1.93 px; the 8 mm lens of ``bench camera`` 0.08 against
    0.16 px (25 views). Filling the field matters most; strong tilts alone (40-60 deg with the
    board smaller in the image) do not help (1.1-2 px). Raises ValueError when the board
    cannot be placed.
    """
    w, h = camera.size
    d0, d1 = default_distance_range(camera, spec, (fill[0], fill[1]))
    poses: list[np.ndarray] = []
    tries = since = 0
    relax = 1.0
    while len(poses) < n:
        tries += 1
        since += 1
        if tries > max_tries:
            raise ValueError(
                f"could only place {len(poses)} of {n} board poses fully in view "
                f"(distance {d0:.0f}-{d1 * relax:.0f} mm, tilt {tilt_deg} deg)")
        if since > 2000:
            relax *= 1.1
            since = 0
        step = 2 * np.pi / n_axes
        axis = _axis_order(n_axes)[len(poses) % n_axes] * step + rng.uniform(-0.25, 0.25) * step
        tilt = np.deg2rad(rng.uniform(*tilt_deg))
        d = rng.uniform(d0 * relax, d1 * relax)
        centre = ((0.5 + rng.uniform(-centre_spread, centre_spread)) * (w - 1),
                  (0.5 + rng.uniform(-centre_spread, centre_spread)) * (h - 1))
        T = pose_from_params(camera, spec, d, centre, tilt, axis, np.deg2rad(rng.uniform(*roll_deg)))
        if pose_in_view(camera, spec, T, border_px):
            poses.append(T)
            since = 0
    return poses


def _axis_order(n: int) -> list[int]:
    """0..n-1 in bit-reversed order (8: 0 4 2 6 1 5 3 7): each next direction far from the last."""
    bits = max(1, int(np.ceil(np.log2(max(n, 2)))))
    order = [int(format(i, f"0{bits}b")[::-1], 2) for i in range(2 ** bits)]
    return [i for i in order if i < n]


def interpolate_pose(T0: np.ndarray, T1: np.ndarray, s: float) -> np.ndarray:
    """Pose between T0 (s = 0) and T1 (s = 1): slerp of the rotation, lerp of the translation."""
    R0, R1 = T0[:3, :3], T1[:3, :3]
    rel, _ = cv2.Rodrigues(np.ascontiguousarray(R0.T @ R1))
    Rs, _ = cv2.Rodrigues(rel * float(s))
    return make_T(R0 @ Rs, (1 - s) * T0[:3, 3] + s * T1[:3, 3])


# ============================================================================ scene
@dataclass
class BoardScene:
    """A target held by a hand in front of the camera: holds a pose, moves to the next, ...

    Frame ``i`` belongs to segment ``k = i // (hold + move)``; the first ``hold_frames`` of a
    segment are still at pose ``k`` (with a small hand tremor), the rest move smoothly to pose
    ``k + 1``. Truth (``frame.meta["truth"]``, JSON-friendly lists): ``corners_px``,
    ``T_cam_board``, ``in_view``, ``still`` (bool), ``pose_index`` (k while still, else None).
    """

    camera: CameraModel
    spec: TargetSpec
    poses: list[np.ndarray]
    seed: int = 0
    name: str = "board"
    nominal_fps: float = 10.0
    hold_frames: int = 12
    move_frames: int = 10
    tremor_mm: float = 0.01
    supersample: int = 2
    render_options: dict = field(default_factory=dict)
    loop: bool = True

    @property
    def period(self) -> int:
        return self.hold_frames + self.move_frames

    def __len__(self) -> int:
        return len(self.poses) * self.period

    @property
    def n_frames(self) -> int:
        """Frames of one pass over every pose (``weldscope sim board`` records this many, at
        most 500; the live GUI loops)."""
        return len(self)

    def pose_at(self, index: int) -> tuple[np.ndarray, bool, int]:
        """(T_cam_board, still, pose index) of frame ``index``."""
        n = len(self.poses)
        k, phase = divmod(int(index), self.period)
        if self.loop:
            k %= n
        else:
            k = min(k, n - 1)
        T0 = self.poses[k]
        if phase < self.hold_frames or (not self.loop and k == n - 1):
            rng = np.random.default_rng((self.seed, int(index), 1))
            T = T0.copy()
            T[:3, 3] += rng.normal(0.0, self.tremor_mm, 3)
            return T, True, k
        t = (phase - self.hold_frames + 1) / (self.move_frames + 1)
        s = t * t * (3 - 2 * t)
        return interpolate_pose(T0, self.poses[(k + 1) % n], s), False, k

    def render(self, index: int) -> Frame:
        T, still, k = self.pose_at(index)
        rng = np.random.default_rng((self.seed, int(index), 2))
        img, truth = render_board(self.camera, T, self.spec, rng=rng, supersample=self.supersample,
                                  **self.render_options)
        meta_truth = {
            "corners_px": truth["corners_px"].tolist(),
            "T_cam_board": truth["T_cam_board"].tolist(),
            "in_view": truth["in_view"],
            "still": still,
            "pose_index": k if still else None,
            "spec": truth["spec"],
            "camera": truth["camera"],
        }
        return Frame(index=int(index), t_s=index / self.nominal_fps, image=img,
                     meta={"source": f"sim:{self.name}", "scene": self.name, "truth": meta_truth})


def make_board_scene(
    seed: int = 0,
    camera: CameraModel | None = None,
    spec: TargetSpec | str | None = None,
    n_poses: int = 22,
    hold_frames: int = 12,
    move_frames: int = 10,
    fps: float = 10.0,
    supersample: int = 1,
    tilt_deg: tuple[float, float] = (20.0, 55.0),
    fill: tuple[float, float] = (0.9, 1.2),
    read_noise_dn: float = 1.5,
    blur_sigma_px: float = 0.6,
    background: float | str = "room",
    hand: bool = True,
    name: str = "board",
    **render_options: Any,
) -> BoardScene:
    """Build a hand-held board scene (see ``BoardScene``). ``spec`` may be a TargetSpec, a
    standard target name or a definition path; default ``chessboard_9x6_7mm`` (fits the paper's
    25 mm profile camera at 300-600 mm). ``supersample`` defaults to 1 for live speed: the
    albedo is area-filtered per sample, so edges stay at their exact sub-pixel position.

    Poses: ``calibration_poses`` (the board fills ``fill`` of the field, tilted ``tilt_deg``
    about both image axes and the diagonals in turn). The default 22 poses x 22 frames = 484
    frames: one pass is ``n_frames``, so ``weldscope sim board`` records 22 still poses."""
    camera = camera or CameraModel.paper_default()
    if spec is None:
        spec = DEFAULT_SIM_TARGET
    if isinstance(spec, str):
        spec = find_target(spec)
    rng = np.random.default_rng(seed)
    poses = calibration_poses(camera, spec, n_poses, rng, tilt_deg=tilt_deg, fill=fill)
    opts = dict(read_noise_dn=read_noise_dn, blur_sigma_px=blur_sigma_px, background=background, hand=hand)
    opts.update(render_options)
    return BoardScene(camera=camera, spec=spec, poses=poses, seed=seed, name=name, nominal_fps=fps,
                      hold_frames=hold_frames, move_frames=move_frames, supersample=supersample,
                      render_options=opts)


@register_scene("board", "A chessboard held by a hand in front of the camera, pausing at poses")
def board_scene(seed: int = 0, **options: Any) -> BoardScene:
    """A chessboard held by a hand in front of the camera, pausing at poses."""
    return make_board_scene(seed=seed, **options)


@register_scene("board_charuco", "A ChArUco board held by a hand in front of the camera, pausing at poses")
def board_charuco_scene(seed: int = 0, **options: Any) -> BoardScene:
    """A ChArUco board held by a hand in front of the camera, pausing at poses."""
    options.setdefault("spec", "charuco_9x6_7mm")
    return make_board_scene(seed=seed, name="board_charuco", **options)


@register_scene("board_acircles", "An asymmetric circle grid held by a hand in front of the camera, pausing at poses")
def board_acircles_scene(seed: int = 0, **options: Any) -> BoardScene:
    """An asymmetric circle grid held by a hand in front of the camera, pausing at poses."""
    options.setdefault("spec", "acircles_4x11_5mm")
    return make_board_scene(seed=seed, name="board_acircles", **options)
