"""Pose-set diversity for hand-eye calibration: is there enough, and varied enough, rotation?

Hand-eye calibration (AX = XB) recovers the sensor's rotation from the *relative* rotations
between robot poses, and its translation from how those rotations move the sensor. It needs
(a) enough poses, (b) large rotations between them, and (c) rotation axes that are not all
parallel — with rotations about a single axis the translation along that axis is not
observable at all. This module measures all three from the flange poses alone, in the tool
(flange) frame the technician jogs in:

- pair angles: the rotation angle between every pair of poses (deg);
- axis spread: how far the relative-rotation axes deviate from their common principal
  direction, as an RMS angle (deg; 0 = all about one axis, 54.7 = isotropic);
- per-axis range: for each tool axis X, Y, Z, the largest rotation component about it
  between any pair (deg).

``assess(T_base_flange_list)`` returns a ``PoseDiversity`` with a 0..1 score, a flag
``degenerate`` (the solve must refuse), and messages naming the missing move, e.g.
"rotate about the tool X axis by 20 deg or more".
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

#: Refuse below this many poses; recommend at least RECOMMENDED_POSES.
MIN_POSES = 5
RECOMMENDED_POSES = 10
#: Refuse when the largest rotation between any two poses is below this (deg). The position error
#: of the result grows like (pose noise) / (rotation): with the largest rotation under 20 deg a
#: 0.1 mm / 0.02 deg robot gives about 1 mm (QA set "weak2": 19.9 deg -> 1.08 mm).
MIN_ROTATION_DEG = 20.0
#: Each tool axis should see at least this much rotation (deg) for a well-conditioned solve.
TARGET_AXIS_RANGE_DEG = 20.0
#: Refuse when the relative-rotation axes deviate from one direction by less than this RMS (deg).
MIN_AXIS_SPREAD_DEG = 4.0
#: Good axis spread (deg RMS) for the score.
TARGET_AXIS_SPREAD_DEG = 30.0
#: Pairs rotating less than this (deg) are too small to define an axis and are ignored.
_AXIS_MIN_ANGLE_DEG = 2.0
#: Eye-in-hand: when the tool turned by MIN_ROTATION_DEG or more but the flange positions all lie
#: within this distance (mm) of each other, the positions are not in mm (metres?). A camera that
#: keeps a fixed board in view while turning 20 deg must travel tens of mm.
MIN_TRAVEL_MM = 5.0
#: The standard plan keeps every pair of requested moves below this angle (deg): OpenCV's
#: Daniilidis method fails at 180 deg motions.
MAX_PLAN_PAIR_DEG = 160.0

AXIS_NAMES = ("X", "Y", "Z")


@dataclass
class PoseDiversity:
    """Diversity of a set of flange poses (all angles in degrees, axes in the tool frame)."""

    n_poses: int
    max_pair_angle_deg: float
    median_pair_angle_deg: float
    axis_spread_deg: float
    principal_axis: np.ndarray  #: unit vector, tool frame, of the dominant rotation axis
    axis_range_deg: np.ndarray  #: (3,) largest rotation about tool X, Y, Z between a pair
    translation_spread_mm: float  #: RMS distance of the flange positions from their mean
    score: float  #: 0 (useless) .. 1 (good), for the meter
    degenerate: bool  #: True: the hand-eye solve must refuse this set
    problems: list[str] = field(default_factory=list)  #: why it is degenerate (refusal text)
    hints: list[str] = field(default_factory=list)  #: what to add next, most important first
    pair_angles_deg: np.ndarray = field(default_factory=lambda: np.zeros(0))
    max_travel_mm: float = 0.0  #: largest distance between two flange positions (mm)

    @property
    def ok(self) -> bool:
        """True when nothing is missing (not degenerate and no hints)."""
        return not self.degenerate and not self.hints

    @property
    def hint(self) -> str:
        """The one message to show next to the meter."""
        if self.problems:
            return self.problems[0]
        if self.hints:
            return self.hints[0]
        return "Pose set is varied enough; capture a few more for redundancy or solve."

    def message(self) -> str:
        """All problems and hints as one text (for an error or a status line)."""
        return " ".join(self.problems + self.hints)

    def to_dict(self) -> dict:
        return {
            "n_poses": self.n_poses,
            "max_pair_angle_deg": self.max_pair_angle_deg,
            "median_pair_angle_deg": self.median_pair_angle_deg,
            "axis_spread_deg": self.axis_spread_deg,
            "axis_range_deg": [float(x) for x in self.axis_range_deg],
            "translation_spread_mm": self.translation_spread_mm,
            "max_travel_mm": self.max_travel_mm,
            "score": self.score,
            "degenerate": self.degenerate,
            "problems": list(self.problems),
            "hints": list(self.hints),
        }


def _axis_phrase(k: int) -> str:
    return f"the tool {AXIS_NAMES[k]} axis"


def _nearest_axis_name(v: np.ndarray) -> str:
    k = int(np.argmax(np.abs(v)))
    if abs(v[k]) > math.cos(math.radians(15)):
        return _axis_phrase(k)
    return f"a tilted tool axis ({v[0]:+.2f}, {v[1]:+.2f}, {v[2]:+.2f})"


def relative_rotvecs(R_list: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation vectors (rad, expressed in the frame of the first pose of each pair) of every pair.

    Returns ``(rotvecs (M, 3), pairs (M, 2))`` for all i < j with ``R_i^T R_j``.
    """
    n = len(R_list)
    ii, jj = np.triu_indices(n, 1)
    rel = np.einsum("mba,mbc->mac", R_list[ii], R_list[jj])  # R_i^T R_j
    rv = np.array([cv2.Rodrigues(np.ascontiguousarray(r))[0].ravel() for r in rel]).reshape(-1, 3)
    return rv, np.column_stack([ii, jj])


def assess(T_base_flange: "list[np.ndarray] | np.ndarray", setup: str = "eye-in-hand") -> PoseDiversity:
    """Measure the diversity of flange poses ``T_base_flange`` (4x4, mm) and say what is missing.

    ``setup`` "eye-in-hand" (camera on the flange, board fixed) also refuses flange positions that
    barely move while the tool turns (positions not in mm); for "eye-to-hand" that is only a hint.
    """
    T = np.asarray(T_base_flange, float).reshape(-1, 4, 4)
    n = len(T)
    problems: list[str] = []
    hints: list[str] = []
    if n < 2:
        rv = np.zeros((0, 3))
    else:
        rv, _ = relative_rotvecs(T[:, :3, :3])
    ang = np.degrees(np.linalg.norm(rv, axis=1)) if len(rv) else np.zeros(0)
    max_ang = float(ang.max()) if ang.size else 0.0
    med_ang = float(np.median(ang)) if ang.size else 0.0
    axis_range = np.degrees(np.abs(rv).max(axis=0)) if len(rv) else np.zeros(3)

    # Spread of relative-rotation axes (sign-free scatter matrix, weighted by angle).
    big = ang > _AXIS_MIN_ANGLE_DEG
    principal = np.array([0.0, 0.0, 1.0])
    spread = 0.0
    if big.sum() >= 1:
        axes = rv[big] / np.linalg.norm(rv[big], axis=1, keepdims=True)
        w = ang[big]
        M = (axes * w[:, None]).T @ axes / w.sum()
        evals, evecs = np.linalg.eigh(M)
        principal = evecs[:, -1]
        spread = math.degrees(math.asin(math.sqrt(min(1.0, max(0.0, 1.0 - evals[-1])))))

    pos = T[:, :3, 3]
    tspread = float(np.sqrt(((pos - pos.mean(axis=0)) ** 2).sum(axis=1).mean())) if n else 0.0
    travel = float(np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2).max()) if n >= 2 else 0.0

    missing_axes = [k for k in range(3) if axis_range[k] < TARGET_AXIS_RANGE_DEG]
    move_texts = [f"rotate about {_axis_phrase(k)} by {TARGET_AXIS_RANGE_DEG:.0f} deg or more" for k in missing_axes]

    if n < MIN_POSES:
        problems.append(
            f"Too few poses: {n} captured, at least {MIN_POSES} are needed ({RECOMMENDED_POSES} or more recommended); "
            f"capture {MIN_POSES - n} more."
        )
    if n >= 2 and max_ang < MIN_ROTATION_DEG:
        problems.append(
            f"Too little rotation: the poses differ by at most {max_ang:.1f} deg; at least {MIN_ROTATION_DEG:.0f} deg is "
            f"needed (30 deg or more recommended). Rotate the tool by 30 deg or more between poses, about at least two "
            "different axes."
        )
    elif n >= 3 and max_ang >= MIN_ROTATION_DEG and spread < MIN_AXIS_SPREAD_DEG:
        perp = int(np.argmin(np.abs(principal)))
        others = [k for k in range(3) if abs(principal[k]) < math.cos(math.radians(30))]
        need = [f"about {_axis_phrase(k)} by {TARGET_AXIS_RANGE_DEG:.0f} deg or more" for k in (others if others else [perp])]
        problems.append(
            f"All rotations so far are about one axis ({_nearest_axis_name(principal)}); the sensor position along it "
            f"cannot be found. Rotate {', and '.join(need)}."
        )
    if n >= 2 and max_ang >= MIN_ROTATION_DEG and travel < MIN_TRAVEL_MM:
        text = (f"The flange positions differ by at most {travel:.2f} mm although the tool turned by {max_ang:.0f} deg: "
                "the positions look like metres (or another unit), not mm. Enter x, y, z in mm "
                "(multiply metres by 1000).")
        if setup == "eye-in-hand":
            problems.append(text)
        else:
            hints.append(text)
    if not problems:
        for t in move_texts:
            hints.append(t[0].upper() + t[1:] + ".")
        if n < RECOMMENDED_POSES:
            hints.append(f"Capture {RECOMMENDED_POSES - n} more poses ({RECOMMENDED_POSES} or more recommended).")

    # Score: geometric mean-like product of the parts, each saturating at its target.
    s_n = min(1.0, n / RECOMMENDED_POSES)
    s_rot = min(1.0, max_ang / (2 * TARGET_AXIS_RANGE_DEG))
    s_spread = min(1.0, spread / TARGET_AXIS_SPREAD_DEG)
    s_axes = float(np.mean(np.minimum(1.0, axis_range / TARGET_AXIS_RANGE_DEG)))
    score = float((s_n * s_rot * s_spread * s_axes) ** 0.25)
    degenerate = bool(problems)
    if degenerate:
        score = min(score, 0.3)
    return PoseDiversity(
        n_poses=n,
        max_pair_angle_deg=max_ang,
        median_pair_angle_deg=med_ang,
        axis_spread_deg=spread,
        principal_axis=principal,
        axis_range_deg=axis_range,
        translation_spread_mm=tspread,
        score=score,
        degenerate=degenerate,
        problems=problems,
        hints=hints,
        pair_angles_deg=ang,
        max_travel_mm=travel,
    )


# --------------------------------------------------------------------------- requested poses
@dataclass(frozen=True)
class PoseRequest:
    """One requested robot move, relative to the start pose, in the tool (flange) frame.

    ``rot_deg`` = rotations about tool X, Y, Z (deg), applied in that order about the board
    centre (the technician reorients the tool, then re-centres the board in the image).
    """

    index: int
    rot_deg: tuple[float, float, float]
    text: str


#: The standard sequence: each move adds rotation about a different tool axis. No two moves are
#: more than 150 deg apart (OpenCV's Daniilidis fails at 180 deg motions, e.g. +90 / -90 turns).
_STANDARD_MOVES: tuple[tuple[float, float, float], ...] = (
    (0, 0, 0), (35, 0, 0), (-35, 0, 0), (0, 35, 0), (0, -35, 0), (0, 0, 75),
    (0, 0, -75), (25, 25, 60), (-25, 25, -60), (25, -25, -60), (-25, -25, 60), (30, -30, 0),
)


def _request_text(k: int, r: tuple[float, float, float]) -> str:
    if not any(r):
        return f"Pose {k + 1}: start pose - board centred in the image, camera square to it, board filling about 2/3 of the view."
    parts = [f"{'tilt' if a < 2 else 'turn'} {v:+.0f} deg about tool {AXIS_NAMES[a]}" for a, v in enumerate(r) if v]
    return f"Pose {k + 1}: from the start pose, " + ", then ".join(parts) + "; re-centre the board in the image."


def plan_requests(n: int = 12, seed: int = 7) -> list[PoseRequest]:
    """``n`` requested moves: the 12 standard ones (tilts up to 35 deg, turns up to +-75 deg, no two
    moves more than 150 deg apart), then pseudo-random combinations (+-25 deg tilts, +-60 deg turns)
    that stay below MAX_PLAN_PAIR_DEG from every earlier move."""
    moves = list(_STANDARD_MOVES[: max(0, n)])
    rng = np.random.default_rng(seed)
    while len(moves) < n:
        m = (round(float(rng.uniform(-25, 25))), round(float(rng.uniform(-25, 25))), round(float(rng.uniform(-60, 60))))
        R = request_rotation(PoseRequest(0, tuple(float(x) for x in m), ""))
        near = any(_angle_deg(request_rotation(PoseRequest(0, tuple(float(x) for x in o), "")).T @ R) > MAX_PLAN_PAIR_DEG
                   or o == m for o in moves)
        if not near:
            moves.append(m)
    return [PoseRequest(k, tuple(float(x) for x in m), _request_text(k, m)) for k, m in enumerate(moves)]


def _angle_deg(R: np.ndarray) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0))))


def request_rotation(req: PoseRequest) -> np.ndarray:
    """Rotation (3x3, tool frame of the start pose) of a request: R_x(a) R_y(b) R_z(c)."""
    a, b, c = np.radians(req.rot_deg)
    rx = cv2.Rodrigues(np.array([a, 0.0, 0.0]))[0]
    ry = cv2.Rodrigues(np.array([0.0, b, 0.0]))[0]
    rz = cv2.Rodrigues(np.array([0.0, 0.0, c]))[0]
    return rx @ ry @ rz


def apply_request(T_base_flange_start: np.ndarray, req: PoseRequest, pivot_base_mm: np.ndarray) -> np.ndarray:
    """Flange pose of a request: the start pose rotated by the request about ``pivot_base_mm`` (mm)."""
    T0 = np.asarray(T_base_flange_start, float)
    R0 = T0[:3, :3]
    Rb = R0 @ request_rotation(req) @ R0.T  # the tool-frame rotation, expressed in the base
    p = np.asarray(pivot_base_mm, float)
    T = np.eye(4)
    T[:3, :3] = Rb @ R0
    T[:3, 3] = Rb @ (T0[:3, 3] - p) + p
    return T
