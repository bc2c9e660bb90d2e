"""Calibration-target detection: chessboard, ChArUco, symmetric and asymmetric circle grids.

``detect_target(image, spec)`` returns a ``Detection`` with sub-pixel image points (px, (u, v)
with the origin at the top-left pixel centre) and the matching board-frame object points (mm,
``spec.object_points()`` order), so ``cv2.calibrateCamera`` can take them directly.

Chessboards: ``cv2.findChessboardCornersSB`` finds and orders the grid (on a 2x downscaled copy
of large images first, which is faster and as robust), then ``cv2.cornerSubPix`` refines every
corner at full resolution with a window sized to the local square size, and
``core.calib.corner_refine.refine_symmetric`` finishes it by point symmetry (cubic-spline
sampling, no pixel locking): on the simulator 0.007-0.013 px rms against 0.034-0.043 px for
cornerSubPix alone (``refine="subpix"``), for ~35 ms per 108-corner view. SB's own
``CALIB_CB_ACCURACY`` refinement was 2-10x *less* accurate than cornerSubPix and 4x slower
(0.05-0.45 px, see ``bench camera``); it stays available as ``refine="sb_accuracy"``. ChArUco
corners start from OpenCV's own corners (a second cornerSubPix in the small gap window made them
worse) and get the symmetry fit with a window inside the white gap between the markers. Corners
whose window is disturbed (a laser line, a glint: ``screen_corners``) or that the fit cannot
locate are dropped from the view; ``Detection.note`` says so. Live preview (``fast=True``)
stops after cornerSubPix.

Point order is canonical: the board is seen from its printed side (x along rows, y along
columns, handedness checked in the image), and for chessboards with an even x odd number of
squares the origin is the inner corner next to the black outer corner square (the printed and
simulated layout of ``calibration_targets``). Boards whose layout is symmetric under a half
turn (odd x odd or even x even squares, symmetric circle grids) cannot be told apart from
their half-turned copy: such detections carry ``orientation_ambiguous=True`` and start at the
corner nearer the image's top-left (fine for intrinsics; a pose-based calibration must avoid
them).

Image files: ``read_image`` / ``list_images`` accept PNG, JPEG, BMP, TIFF, colour or grey, 8 or
16 bit, of any resolution.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from calibration_targets.spec import TargetSpec
from core.calib.corner_refine import refine_symmetric_detailed
from core.errors import InputError

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 0.001)

#: Corner refinement choices of ``detect_target``.
REFINE_CHOICES = ("symmetric", "subpix", "sb_accuracy", "none")

#: Symmetric-refinement window radius as a fraction of the smallest corner spacing, and its px range.
_SYMMETRIC_HALF_REL, _SYMMETRIC_HALF_PX = 0.3, (3, 20)


# =========================================================================== result
@dataclass
class Detection:
    """One view's detection.

    Attributes:
        found: the target was found with enough points to use the view.
        image_points: (N, 2) float64 px (distorted image coordinates).
        object_points: (N, 3) float64 mm, board frame (``spec.object_points()[point_ids]``).
        point_ids: (N,) indices into ``spec.object_points()`` (all of them unless ChArUco).
        image_size: (width, height) px of the image.
        message: why the view was not usable (empty when found).
        name: label of the view (file name or "live #12").
        orientation_ambiguous: the board's half-turn cannot be told from the image.
        marker_corners: ChArUco only: list of (4, 2) detected marker corners (for overlays).
        time_s: detection wall time.
        note: what the refinement dropped and why (``CornerScreen.note``), "" when nothing.
    """

    found: bool
    image_points: np.ndarray
    object_points: np.ndarray
    point_ids: np.ndarray
    image_size: tuple[int, int]
    message: str = ""
    name: str = ""
    orientation_ambiguous: bool = False
    marker_corners: list = field(default_factory=list)
    time_s: float = 0.0
    note: str = ""

    @property
    def n_points(self) -> int:
        return int(len(self.image_points))

    @classmethod
    def failed(cls, image_size: tuple[int, int], message: str, name: str = "") -> "Detection":
        return cls(False, np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0, int), tuple(image_size), message, name)


# =========================================================================== image files
def list_images(folder: str | Path) -> list[Path]:
    """Image files (PNG/JPEG/BMP/TIFF, any case) directly in ``folder``, sorted by name.

    Raises InputError when the folder does not exist or holds no image.
    """
    folder = Path(folder)
    if not folder.exists():
        raise InputError(f"The image folder {folder} does not exist.")
    if not folder.is_dir():
        raise InputError(f"{folder} is not a folder; give the folder that holds the calibration images.")
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS)
    if not files:
        others = sorted(p.name for p in folder.iterdir() if p.is_file())[:5]
        hint = f" It holds: {', '.join(others)}." if others else " It is empty."
        raise InputError(
            f"No images (PNG, JPEG, BMP, TIFF) in {folder}.{hint} Put the calibration photos there."
        )
    return files


def read_image(path: str | Path) -> np.ndarray:
    """Read an image file as grey or BGR (uint8/uint16). Raises InputError naming the file."""
    path = Path(path)
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError as exc:
        raise InputError(f"Cannot read {path}: {exc.strerror or exc}.") from None
    if data.size == 0:
        raise InputError(f"{path} is empty (0 bytes); replace or remove it.")
    img = cv2.imdecode(data, cv2.IMREAD_ANYDEPTH | cv2.IMREAD_ANYCOLOR)
    if img is None:
        raise InputError(
            f"{path} is not a readable image (damaged, truncated or not PNG/JPEG/BMP/TIFF); "
            "replace or remove it."
        )
    if img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    return img


def to_gray8(image: np.ndarray) -> np.ndarray:
    """Grey uint8 copy of a grey/BGR/BGRA image of depth 8 or 16 bit (or float in [0, 1])."""
    img = np.asarray(image)
    if img.ndim == 3:
        if img.shape[2] == 1:
            img = img[..., 0]
        elif img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
        else:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.dtype == np.uint8:
        return np.ascontiguousarray(img)
    if img.dtype.kind == "f":
        return np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)
    top = float(img.max()) if img.size else 1.0
    return cv2.convertScaleAbs(img, alpha=255.0 / max(top, 1.0))


def to_gray_float(image: np.ndarray) -> np.ndarray:
    """Grey float32 copy at the image's full bit depth (for sub-pixel refinement of 16-bit images)."""
    img = np.asarray(image)
    if img.ndim == 3:
        code = {1: None, 4: cv2.COLOR_BGRA2GRAY}.get(img.shape[2], cv2.COLOR_BGR2GRAY)
        img = img[..., 0] if code is None else cv2.cvtColor(img, code)
    return img.astype(np.float32)


def image_size_of(image: np.ndarray) -> tuple[int, int]:
    h, w = image.shape[:2]
    return (int(w), int(h))


# =========================================================================== dispatch
def detect_target(
    image: np.ndarray,
    spec: TargetSpec,
    fast: bool = False,
    refine: str = "symmetric",
    name: str = "",
    diagnose: bool = False,
) -> Detection:
    """Detect ``spec`` in ``image`` (grey or BGR, 8/16 bit).

    Args:
        fast: live-preview mode: search on a copy downscaled to <= 640 px, no exhaustive retry;
            points are refined at full resolution by cornerSubPix only (good to ~0.1 px).
        refine: chessboards and ChArUco: "symmetric" (default: cornerSubPix, then the
            point-symmetry refinement of ``core.calib.corner_refine``), "subpix" (cornerSubPix
            with an adaptive window only); chessboards also "sb_accuracy"
            (findChessboardCornersSB's CALIB_CB_ACCURACY) or "none".
        diagnose: on failure, look for a board of a neighbouring size to explain the usual
            inner-corners-vs-squares mistake (slower; use for files, not live video).
    """
    t0 = time.perf_counter()
    grey = to_gray8(image)
    size = image_size_of(grey)
    if refine not in REFINE_CHOICES:
        raise ValueError(f"refine must be one of {', '.join(REFINE_CHOICES)}, not {refine!r}")
    fine = None if fast or refine != "symmetric" else to_gray_float(image)
    if spec.kind == "chessboard":
        det = _detect_chessboard(grey, spec, fast, refine, fine)
        if not det.found and diagnose:
            det.message = diagnose_chessboard(grey, spec)
    elif spec.kind == "charuco":
        det = _detect_charuco(grey, spec, fine)
    else:
        det = _detect_circles(grey, spec, fast)
        if not det.found and diagnose:
            det.message = diagnose_circles(grey, spec)
    det.image_size = size
    det.name = name
    det.time_s = time.perf_counter() - t0
    return det


# =========================================================================== chessboard
def _downscale_factor(grey: np.ndarray, target_long: int) -> int:
    long_side = max(grey.shape[:2])
    f = 1
    while long_side / (f + 1) >= target_long * 0.75 and long_side / f > target_long:
        f += 1
    return f


def _find_sb(grey: np.ndarray, pattern: tuple[int, int], factor: int, flags: int) -> np.ndarray | None:
    """SB search on a copy downscaled by the integer ``factor``; corners in full-res px."""
    small = grey if factor == 1 else cv2.resize(grey, (grey.shape[1] // factor, grey.shape[0] // factor),
                                                 interpolation=cv2.INTER_AREA)
    ok, c = cv2.findChessboardCornersSB(small, pattern, flags=flags)
    if not ok or c is None:
        return None
    c = c.reshape(-1, 2).astype(np.float64)
    # INTER_AREA by an integer factor: small pixel i covers full pixels [f i, f i + f - 1].
    return c * factor + (factor - 1) / 2.0


def _find_classic(grey: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    ok, c = cv2.findChessboardCorners(grey, pattern, flags=flags)
    return c.reshape(-1, 2).astype(np.float64) if ok and c is not None else None


def _grid_spacing_px(pts: np.ndarray, cols: int, rows: int) -> float:
    g = pts.reshape(rows, cols, 2)
    d = []
    if cols > 1:
        d.append(np.linalg.norm(np.diff(g, axis=1), axis=2).min())
    if rows > 1:
        d.append(np.linalg.norm(np.diff(g, axis=0), axis=2).min())
    return float(min(d))


def refine_corners(grey: np.ndarray, pts: np.ndarray, cols: int, rows: int) -> np.ndarray:
    """cornerSubPix with a half-window of ~1/4 of the smallest corner spacing (3-15 px).

    A corner that moves more than a third of the spacing (a window caught on something else)
    keeps its unrefined position.
    """
    spacing = _grid_spacing_px(pts, cols, rows)
    half = int(np.clip(round(0.25 * spacing), 3, 15))
    # The window must stay inside the image for every corner.
    refined = cv2.cornerSubPix(grey, pts.astype(np.float32).reshape(-1, 1, 2).copy(), (half, half), (-1, -1),
                               _SUBPIX_CRITERIA).reshape(-1, 2).astype(np.float64)
    moved = np.linalg.norm(refined - pts, axis=1) > spacing / 3
    refined[moved] = pts[moved]
    return refined


@dataclass
class CornerScreen:
    """Which corners survive the point-symmetry refinement (``screen_corners``).

    Attributes:
        points_px: (N, 2) refined corners (the input where a corner was not refined).
        keep: (N,) use the corner. False where its window is disturbed (a thin bright line such
            as a laser stripe, a glint or dirt off the corner's centre: peak asymmetry above
            ``PEAK_ASYMMETRY_FACTOR`` x the view's median) or where the refinement failed
            inside the image (its start from cornerSubPix is then not trustworthy either).
            Corners too near the image border to be refined are kept as they were.
        disturbed: (N,) dropped because of a disturbed window.
        note: technician-readable summary ("" when every corner is kept).
    """

    points_px: np.ndarray
    keep: np.ndarray
    disturbed: np.ndarray
    note: str = ""


#: A corner whose peak asymmetry exceeds this many times the view's median is disturbed. On the
#: simulator clean corners stay below 2x (noise 1-3 DN, blur 0.7-3 px); a laser line 1.5-8 px
#: off a corner gives 3.6-9x.
PEAK_ASYMMETRY_FACTOR = 2.5
#: Fewest corners that must survive the screen (fraction of the detected ones); below it the
#: refinement is distrusted as a whole (e.g. a very blurred view) and only cornerSubPix is used.
MIN_KEPT_FRACTION = 0.5


def screen_corners(fine: np.ndarray, pts: np.ndarray, half_px: int, drop_unrefined: bool = True) -> CornerScreen:
    """Point-symmetry refinement (``core.calib.corner_refine``) of ``pts`` with a ``half_px``
    window, and the corners to drop (see ``CornerScreen``). ``drop_unrefined=False`` keeps the
    corners the refinement could not handle at their input positions (ChArUco: OpenCV's own
    corners are good enough)."""
    r = refine_symmetric_detailed(fine, pts, int(half_px))
    peak = r.peak_asymmetry
    med = float(np.nanmedian(peak[r.ok])) if r.ok.any() else float("nan")
    disturbed = r.ok & np.isfinite(peak) & (peak > PEAK_ASYMMETRY_FACTOR * med) if np.isfinite(med) else \
        np.zeros(len(pts), bool)
    failed = r.inside & ~r.ok
    drop = disturbed | (failed if drop_unrefined else np.zeros(len(pts), bool))
    if len(pts) and (len(pts) - drop.sum()) < MIN_KEPT_FRACTION * len(pts):
        return CornerScreen(r.points_px, np.ones(len(pts), bool), np.zeros(len(pts), bool),
                            f"the point-symmetry refinement failed on {int(failed.sum() + disturbed.sum())} of "
                            f"{len(pts)} corners (blurred or low-contrast view?); cornerSubPix positions are used")
    parts = []
    if disturbed.any():
        parts.append(f"{int(disturbed.sum())} with a disturbed window (laser line, glare or dirt near the corner)")
    if (failed & drop).any():
        parts.append(f"{int((failed & drop).sum())} that could not be located to sub-pixel accuracy")
    note = ("dropped " + " and ".join(parts) + f"; {int((~drop).sum())} of {len(pts)} corners used") if parts else ""
    return CornerScreen(r.points_px, ~drop, disturbed, note)


def _detect_chessboard(grey: np.ndarray, spec: TargetSpec, fast: bool, refine: str,
                       fine: np.ndarray | None = None) -> Detection:
    pattern = spec.pattern_size
    size = image_size_of(grey)
    base = cv2.CALIB_CB_NORMALIZE_IMAGE
    pts = None
    if fast:
        pts = _find_sb(grey, pattern, _downscale_factor(grey, 640), base)
    elif refine == "sb_accuracy":
        pts = _find_sb(grey, pattern, 1, base | cv2.CALIB_CB_ACCURACY)
        if pts is None:
            pts = _find_sb(grey, pattern, 1, base | cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_EXHAUSTIVE)
    else:
        f = _downscale_factor(grey, 700)
        if f > 1:
            pts = _find_sb(grey, pattern, f, base)
        if pts is None:
            pts = _find_sb(grey, pattern, 1, base)
        if pts is None:
            pts = _find_sb(grey, pattern, 1, base | cv2.CALIB_CB_EXHAUSTIVE)
        if pts is None:
            pts = _find_classic(grey, pattern)
    if pts is None:
        return Detection.failed(
            size,
            f"no chessboard with {spec.cols} x {spec.rows} inner corners found (check that the whole "
            "board and its white border are in view, sharp and evenly lit)",
        )
    if refine in ("symmetric", "subpix") or (fast and refine != "none"):
        pts = refine_corners(grey, pts, spec.cols, spec.rows)
    pts, ambiguous = canonical_chessboard_order(grey, pts, spec)
    ids = np.arange(spec.n_points)
    obj = spec.object_points()
    note = ""
    if fine is not None:
        half = int(np.clip(round(_SYMMETRIC_HALF_REL * _grid_spacing_px(pts, spec.cols, spec.rows)), *_SYMMETRIC_HALF_PX))
        sc = screen_corners(fine, pts, half)
        pts, ids, obj, note = sc.points_px[sc.keep], ids[sc.keep], obj[sc.keep], sc.note
        if len(ids) < 4:
            return Detection.failed(size, "the chessboard was found but too few of its corners could be located "
                                          "precisely (" + sc.note + ")")
    return Detection(True, pts, obj, ids, size, orientation_ambiguous=ambiguous, note=note)


def _handedness(g: np.ndarray) -> float:
    """Sign of (row direction x column direction) in the image; > 0 = printed side seen."""
    a = g[0, -1] - g[0, 0]
    b = g[-1, 0] - g[0, 0]
    return float(a[0] * b[1] - a[1] * b[0])


def _patch_mean(grey: np.ndarray, p: np.ndarray, r: int) -> float:
    h, w = grey.shape
    x, y = int(round(p[0])), int(round(p[1]))
    x0, x1, y0, y1 = max(0, x - r), min(w, x + r + 1), max(0, y - r), min(h, y + r + 1)
    if x1 <= x0 or y1 <= y0:
        return float("nan")
    return float(grey[y0:y1, x0:x1].mean())


def canonical_chessboard_order(grey: np.ndarray, pts: np.ndarray, spec: TargetSpec) -> tuple[np.ndarray, bool]:
    """Reorder detected chessboard corners to ``spec.object_points()`` order (see module doc).

    Returns (points (N, 2), orientation_ambiguous).
    """
    cols, rows = spec.cols, spec.rows
    g = pts.reshape(rows, cols, 2)
    if _handedness(g) < 0:
        g = g[:, ::-1]  # mirrored order: the same corners read from the other side
    sx, sy = spec.squares
    if (sx + sy) % 2 == 1:
        # With an odd number of squares in total, a half turn swaps the colours of the squares
        # between the corners: the square between corners (r, c) and (r + 1, c + 1) is black when
        # r + c is even (the printed layout: the outer square diagonal to corner 0 is black). Its
        # centre is inside the image whenever the corners are, so this works up to the image
        # edge (QA: the earlier test of the outer square beyond corner 0 was skipped there, and
        # the half turn went unnoticed).
        spacing = _grid_spacing_px(g.reshape(-1, 2), cols, rows)
        r = max(1, int(spacing * 0.15))
        centres = 0.25 * (g[:-1, :-1] + g[1:, 1:] + g[:-1, 1:] + g[1:, :-1])
        means = np.array([[_patch_mean(grey, p, r) for p in row] for row in centres])
        black = (np.add.outer(np.arange(rows - 1), np.arange(cols - 1)) % 2) == 0
        ok = np.isfinite(means)
        if not (ok & black).any() or not (ok & ~black).any():
            return _origin_near_top_left(g), True
        if means[ok & black].mean() > means[ok & ~black].mean():
            g = g[::-1, ::-1]  # origin belongs next to the black corner square
        return g.reshape(-1, 2).copy(), False
    return _origin_near_top_left(g), True


def _origin_near_top_left(g: np.ndarray) -> np.ndarray:
    """Of a grid and its half-turned copy, the one whose first point is nearer the image origin."""
    if g[-1, -1].sum() < g[0, 0].sum():
        g = g[::-1, ::-1]
    return g.reshape(-1, 2).copy()


def largest_chessboard(grey: np.ndarray, near: tuple[int, int] | None = None) -> tuple[int, int] | None:
    """(cols, rows) inner corners of the largest chessboard in view, or None.

    Two searches, the larger result wins: ``findChessboardCornersSB`` with CALIB_CB_LARGER grows
    a 3x3 seed towards the whole board (its meta output has the board's size; on small or
    oblique boards it can stop short), and, when ``near`` (the size the user asked for) is
    given, every size within +-2 of it in either orientation, tried largest first. A search that
    stopped at the first hit would report a sub-board (a 7x5 search on a 9x6 board finds 6x4).
    """
    f = _downscale_factor(grey, 800)
    small = grey if f == 1 else cv2.resize(grey, (grey.shape[1] // f, grey.shape[0] // f), interpolation=cv2.INTER_AREA)
    flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_LARGER
    best = None
    for seed in ((3, 3), (4, 3)):
        try:
            ok, _c, meta = cv2.findChessboardCornersSBWithMeta(small, seed, flags)
        except cv2.error:
            continue
        if ok and meta is not None and meta.ndim == 2:
            size = (int(meta.shape[1]), int(meta.shape[0]))
            if best is None or size[0] * size[1] > best[0] * best[1]:
                best = size
        if best is not None:
            break
    if near is not None:
        c, r = near
        cands = {(a, b) for dc in range(-2, 3) for dr in range(-2, 3)
                 for a, b in ((c + dc, r + dr), (r + dr, c + dc)) if min(a, b) >= 3 and (a, b) != (c, r)}
        for a, b in sorted(cands, key=lambda s: -s[0] * s[1]):
            if best is not None and a * b <= best[0] * best[1]:
                break
            try:
                ok, _ = cv2.findChessboardCornersSB(small, (a, b), cv2.CALIB_CB_NORMALIZE_IMAGE)
            except cv2.error:
                ok = False
            if ok:
                best = (a, b)
                break
    return best


def diagnose_chessboard(grey: np.ndarray, spec: TargetSpec) -> str:
    """Explain a failed chessboard detection: the size of the board that is in view, if any."""
    c, r = spec.cols, spec.rows
    found = largest_chessboard(grey, near=(c, r))
    if found is not None:
        lo, hi = sorted(found)
        cc, rr = (hi, lo) if c >= r else (lo, hi)  # in the same orientation as the requested size
        if (cc, rr) != (c, r):
            return (
                f"no {c} x {r} chessboard, but a chessboard with {cc} x {rr} inner corners "
                f"({cc + 1} x {rr + 1} squares) is in view. Count inner corners (where four squares "
                f"meet), not squares: use --cols {cc} --rows {rr} if that is your board"
            )
    mean = float(grey.mean())
    if mean < 25:
        return f"no chessboard found; the image is very dark (mean {mean:.0f}/255): add light or exposure"
    if mean > 235:
        return f"no chessboard found; the image is nearly white (mean {mean:.0f}/255): reduce exposure"
    lap = float(cv2.Laplacian(grey, cv2.CV_32F).var())
    if lap < 15:
        return "no chessboard found; the image looks blurred: focus the lens or hold the board still"
    return (
        f"no chessboard with {spec.cols} x {spec.rows} inner corners found (check that the whole board "
        "and its white border are in view, sharp and evenly lit)"
    )


# =========================================================================== ChArUco
_CHARUCO_CACHE: dict = {}


def _charuco_detector(spec: TargetSpec):
    if spec not in _CHARUCO_CACHE:
        board = spec.charuco_board()
        cp = cv2.aruco.CharucoParameters()
        cp.tryRefineMarkers = True
        dp = cv2.aruco.DetectorParameters()
        dp.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        _CHARUCO_CACHE[spec] = (board, cv2.aruco.CharucoDetector(board, cp, dp))
    return _CHARUCO_CACHE[spec]


MIN_CHARUCO_CORNERS = 6


def _detect_charuco(grey: np.ndarray, spec: TargetSpec, fine: np.ndarray | None = None) -> Detection:
    size = image_size_of(grey)
    board, detector = _charuco_detector(spec)
    corners, ids, marker_corners, marker_ids = detector.detectBoard(grey)
    markers = [np.asarray(m, float).reshape(4, 2) for m in (marker_corners or [])]
    n_markers = 0 if marker_ids is None else len(marker_ids)
    if ids is None or corners is None or len(ids) < MIN_CHARUCO_CORNERS:
        n = 0 if ids is None else len(ids)
        msg = (f"ChArUco board not found ({n_markers} markers, {n} corners; need {MIN_CHARUCO_CORNERS}+ "
               f"corners). Check the dictionary ({spec.aruco_dict}), the square/marker sizes and the light")
        det = Detection.failed(size, msg)
        det.marker_corners = markers
        return det
    ids = np.asarray(ids).ravel().astype(int)
    pts = np.asarray(corners, float).reshape(-1, 2)
    if board.checkCharucoCornersCollinear(ids.reshape(-1, 1).astype(np.int32)):
        det = Detection.failed(size, "the detected ChArUco corners lie on one line; show more of the board")
        det.marker_corners = markers
        return det
    spacing_px = _charuco_spacing_px(pts, ids, spec)
    # Keep the window inside the white gap between a corner and the markers next to it.
    gap = (spec.square_mm - spec.marker_mm) / 2 / spec.square_mm
    half = int(np.clip(round(0.9 * gap * spacing_px), 2, 15))
    note = ""
    if fine is not None:
        # OpenCV's corners are already refined; a second cornerSubPix in the small gap window
        # made them worse (QA: 0.06 -> 0.11 px rms, single corners to 2 px). The symmetry fit
        # starts from them, and keeps them where it cannot do better.
        sc = screen_corners(fine, pts, max(2, half), drop_unrefined=False)
        refined, note = sc.points_px[sc.keep], sc.note
        ids = ids[sc.keep]
    else:
        refined = cv2.cornerSubPix(grey, pts.astype(np.float32).reshape(-1, 1, 2).copy(), (half, half), (-1, -1),
                                   _SUBPIX_CRITERIA).reshape(-1, 2).astype(np.float64)
        moved = np.linalg.norm(refined - pts, axis=1) > spacing_px / 3
        refined[moved] = pts[moved]
    if len(ids) < MIN_CHARUCO_CORNERS:
        det = Detection.failed(size, "the ChArUco board was found but too few of its corners could be located "
                                     "precisely (" + note + ")")
        det.marker_corners = markers
        return det
    order = np.argsort(ids)
    ids, refined = ids[order], refined[order]
    obj = spec.object_points()[ids]
    return Detection(True, refined, obj, ids, size, marker_corners=markers, note=note)


def _charuco_spacing_px(pts: np.ndarray, ids: np.ndarray, spec: TargetSpec) -> float:
    """Smallest image distance between detected corners that are grid neighbours."""
    cols = spec.cols
    pos = {int(i): p for i, p in zip(ids, pts)}
    d = []
    for i, p in pos.items():
        for j in ((i + 1) if (i + 1) % cols else None, i + cols):
            if j is not None and j in pos:
                d.append(np.linalg.norm(pos[j] - p))
    if d:
        return float(min(d))
    return float(np.min(np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(len(pts)) * 1e9))


# =========================================================================== circle grids
def blob_detector_for(size: tuple[int, int], spec: TargetSpec | None = None):
    """SimpleBlobDetector for dark dots, its area limits scaled to the image size (w, h)."""
    w, h = size
    area = float(w * h)
    p = cv2.SimpleBlobDetector_Params()
    p.filterByColor = True
    p.blobColor = 0
    p.minThreshold, p.maxThreshold, p.thresholdStep = 20, 230, 10
    p.minRepeatability = 2
    p.filterByArea = True
    p.minArea = max(9.0, 1.5e-5 * area)           # 1280x1024: ~20 px (a ~5 px dot)
    p.maxArea = 0.04 * area
    p.filterByCircularity = True
    p.minCircularity = 0.5                        # ellipses of strongly tilted boards
    p.filterByConvexity = True
    p.minConvexity = 0.85
    p.filterByInertia = True
    p.minInertiaRatio = 0.08
    p.minDistBetweenBlobs = max(2.0, 0.003 * np.hypot(w, h))
    return cv2.SimpleBlobDetector_create(p)


def _detect_circles(grey: np.ndarray, spec: TargetSpec, fast: bool) -> Detection:
    """Circle grids via ``core.calib.circle_grid.find_circle_grid`` (fallback searches, then
    darkness-weighted centre refinement; the perspective bias of the centres is corrected in
    ``calibrate_intrinsics(target=spec)``, ``core.calib.circle_bias``)."""
    from core.calib.circle_grid import find_circle_grid

    size = image_size_of(grey)
    pts = find_circle_grid(grey, spec, fast)
    if pts is None:
        return Detection.failed(
            size, f"no {spec.label()} found (check that every circle is in view, sharp and evenly lit)")
    return Detection(True, np.asarray(pts, np.float64).reshape(-1, 2), spec.object_points(), np.arange(spec.n_points),
                     size, orientation_ambiguous=spec.kind == "circles")


def diagnose_circles(grey: np.ndarray, spec: TargetSpec) -> str:
    """Explain a failed circle-grid detection (blob count, neighbouring sizes)."""
    keypoints = blob_detector_for(image_size_of(grey), spec).detect(grey)
    n = len(keypoints)
    flags = cv2.CALIB_CB_ASYMMETRIC_GRID if spec.kind == "acircles" else cv2.CALIB_CB_SYMMETRIC_GRID
    c, r = spec.cols, spec.rows
    for cc, rr in [(r, c), (c + 1, r), (c, r + 1), (c - 1, r), (c, r - 1)]:
        if cc >= 2 and rr >= 2 and (cc, rr) != (c, r):
            ok, _ = cv2.findCirclesGrid(grey, (cc, rr), flags=flags, blobDetector=blob_detector_for(image_size_of(grey)))
            if ok:
                return (f"no {c} x {r} grid, but a {cc} x {rr} circle grid is in view: use --cols {cc} --rows {rr} "
                        "if that is your target")
    return (f"no {spec.label()} found: {n} dark dots seen, {spec.n_points} needed "
            "(check that every circle is in view, sharp and evenly lit)")


# =========================================================================== files in bulk
def detect_files(
    paths: list[Path],
    spec: TargetSpec,
    skip_unreadable: bool = False,
    diagnose_first: int = 3,
    progress=None,
) -> list[Detection]:
    """Read and detect every image file; returns one Detection per file, named by file name.

    Raises InputError naming the file for an unreadable image (unless ``skip_unreadable``, which
    lists it as a failed view) and naming the files and sizes when the images differ in size.
    The first ``diagnose_first`` failures get a diagnosis (wrong board size, dark, blurred).
    """
    from core.progress import report

    dets: list[Detection] = []
    sizes: dict[tuple[int, int], list[str]] = {}
    diagnosed = 0
    for k, p in enumerate(paths):
        report(progress, k / max(1, len(paths)), f"detecting {p.name} ({k + 1}/{len(paths)})")
        try:
            img = read_image(p)
        except InputError as exc:
            if not skip_unreadable:
                raise
            dets.append(Detection.failed((0, 0), str(exc), p.name))
            continue
        size = image_size_of(img)
        sizes.setdefault(size, []).append(p.name)
        det = detect_target(img, spec, name=p.name, diagnose=diagnosed < diagnose_first)
        if not det.found:
            diagnosed += 1
        dets.append(det)
    if len(sizes) > 1:
        main = max(sizes, key=lambda s: len(sizes[s]))
        odd = [f"{n} is {w}x{h} px" for (w, h), names in sizes.items() if (w, h) != main for n in names]
        raise InputError(
            f"The images differ in size: most are {main[0]}x{main[1]} px but " + ", ".join(odd[:6])
            + (" ..." if len(odd) > 6 else "") + ". A calibration is for one camera at one resolution: "
            "remove the odd images or calibrate each size separately."
        )
    report(progress, 1.0, f"{sum(d.found for d in dets)} of {len(dets)} views detected")
    return dets
