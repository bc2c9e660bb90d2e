"""Robot flange-pose conventions and the pose CSV file.

A robot controller reports its flange (or tool) pose as a position in mm plus an orientation
in one of several vendor conventions. Weldscope turns every one of them into the 4x4 transform
``T_base_flange`` (mm), which maps flange-frame points into the robot base frame.

Conventions (angles in degrees, positions in mm, all named explicitly by the user):

``xyzquat``
    x, y, z, then a unit quaternion **w, x, y, z** (scalar first).
``abb-quat``
    ABB robtarget orientation q1, q2, q3, q4 = **w, x, y, z** (scalar first). Numerically the same
    as ``xyzquat``; it has its own name so that the file says where the numbers came from.
``kuka-abc``
    KUKA A, B, C: intrinsic Z-Y'-X'' Euler angles, A about Z, then B about the new Y, then C
    about the newest X: ``R = R_z(A) @ R_y(B) @ R_x(C)``.
``fanuc-wpr``
    Fanuc W, P, R: rotations about the **fixed** base axes, first W about X, then P about Y, then
    R about Z: ``R = R_z(R) @ R_y(P) @ R_x(W)``. The columns hold W, P, R in that order.

KUKA ABC and Fanuc WPR describe the same rotation family with the angles listed in the opposite
order (A = R, B = P, C = W).

Pose CSV (see docs/hand-eye.md): a header row ``image,x,y,z,a,b,c[,d]`` and one row per
pose; ``a,b,c`` are the convention's three angles, or ``a,b,c,d`` the quaternion w,x,y,z.
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.camera import make_T, rot_x, rot_y, rot_z
from core.errors import InputError

#: Pose formats accepted everywhere (CLI ``--pose-format``, the GUI, the pose protocol).
POSE_FORMATS: tuple[str, ...] = ("xyzquat", "kuka-abc", "abb-quat", "fanuc-wpr")

#: Human-readable description of each format's angle columns.
FORMAT_COLUMNS: dict[str, str] = {
    "xyzquat": "x, y, z (mm), quaternion w, x, y, z",
    "abb-quat": "x, y, z (mm), q1, q2, q3, q4 (= w, x, y, z)",
    "kuka-abc": "x, y, z (mm), A, B, C (deg; R = Rz(A) Ry(B) Rx(C))",
    "fanuc-wpr": "x, y, z (mm), W, P, R (deg; R = Rz(R) Ry(P) Rx(W))",
}

#: A quaternion whose norm is further than this from 1 is refused (typing error, wrong column).
QUAT_NORM_TOLERANCE = 1e-2


def n_values(fmt: str) -> int:
    """Number of numbers of one pose in ``fmt``: 7 for quaternions, 6 for Euler angles."""
    check_format(fmt)
    return 7 if fmt in ("xyzquat", "abb-quat") else 6


def check_format(fmt: str) -> str:
    if fmt not in POSE_FORMATS:
        raise InputError(
            f"Unknown pose format '{fmt}'. Use one of: {', '.join(POSE_FORMATS)} "
            "(xyzquat/abb-quat: quaternion w,x,y,z; kuka-abc: KUKA A,B,C; fanuc-wpr: Fanuc W,P,R)."
        )
    return fmt


# --------------------------------------------------------------------------- quaternions
def quat_to_R(q: np.ndarray) -> np.ndarray:
    """3x3 rotation of a unit quaternion (w, x, y, z); the quaternion is normalised first."""
    w, x, y, z = np.asarray(q, float).reshape(4) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def R_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with w >= 0 of a 3x3 rotation (Shepperd's method)."""
    R = np.asarray(R, float)
    tr = np.trace(R)
    cands = np.array([tr, R[0, 0], R[1, 1], R[2, 2]])
    k = int(np.argmax(cands))
    if k == 0:
        s = math.sqrt(1.0 + tr) * 2
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif k == 1:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif k == 2:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


# --------------------------------------------------------------------------- Euler conventions
def zyx_to_R(rz_deg: float, ry_deg: float, rx_deg: float) -> np.ndarray:
    """R = R_z(rz) R_y(ry) R_x(rx), angles in degrees."""
    return rot_z(math.radians(rz_deg)) @ rot_y(math.radians(ry_deg)) @ rot_x(math.radians(rx_deg))


def R_to_zyx(R: np.ndarray) -> tuple[float, float, float]:
    """(rz, ry, rx) in degrees with R = R_z(rz) R_y(ry) R_x(rx); ry in [-90, 90].

    At the gimbal lock (ry = +-90 deg) only rz -/+ rx is defined; rz is then set to 0.
    """
    R = np.asarray(R, float)
    cy = math.hypot(R[0, 0], R[1, 0])
    ry = math.atan2(-R[2, 0], cy)
    if cy > 1e-9:
        rz = math.atan2(R[1, 0], R[0, 0])
        rx = math.atan2(R[2, 1], R[2, 2])
    else:  # gimbal lock
        rz = 0.0
        rx = math.atan2(R[0, 1], R[1, 1]) if ry > 0 else math.atan2(-R[0, 1], R[1, 1])
    return math.degrees(rz), math.degrees(ry), math.degrees(rx)


def kuka_abc_to_R(a_deg: float, b_deg: float, c_deg: float) -> np.ndarray:
    """KUKA A, B, C (deg): intrinsic Z-Y'-X'', R = R_z(A) R_y(B) R_x(C)."""
    return zyx_to_R(a_deg, b_deg, c_deg)


def R_to_kuka_abc(R: np.ndarray) -> tuple[float, float, float]:
    """KUKA (A, B, C) in degrees of a rotation; B in [-90, 90]."""
    return R_to_zyx(R)


def fanuc_wpr_to_R(w_deg: float, p_deg: float, r_deg: float) -> np.ndarray:
    """Fanuc W, P, R (deg): fixed-axis X then Y then Z, R = R_z(R) R_y(P) R_x(W)."""
    return zyx_to_R(r_deg, p_deg, w_deg)


def R_to_fanuc_wpr(R: np.ndarray) -> tuple[float, float, float]:
    """Fanuc (W, P, R) in degrees of a rotation; P in [-90, 90]."""
    rz, ry, rx = R_to_zyx(R)
    return rx, ry, rz


# --------------------------------------------------------------------------- poses <-> T
def pose_to_T(values: "np.ndarray | list[float]", fmt: str, where: str = "pose") -> np.ndarray:
    """4x4 ``T_base_flange`` (mm) from a pose's numbers in the convention ``fmt``.

    Args:
        values: x, y, z (mm) then 3 angles (deg) or a quaternion w, x, y, z.
        fmt: one of POSE_FORMATS.
        where: names the pose in error messages (file and row).
    """
    check_format(fmt)
    v = np.asarray(values, float).ravel()
    need = n_values(fmt)
    if v.size != need:
        raise InputError(
            f"{where}: the {fmt} format needs {need} numbers ({FORMAT_COLUMNS[fmt]}), got {v.size}."
        )
    if not np.all(np.isfinite(v)):
        raise InputError(f"{where}: the pose contains a value that is not a number.")
    t = v[:3]
    if fmt in ("xyzquat", "abb-quat"):
        q = v[3:7]
        n = float(np.linalg.norm(q))
        if abs(n - 1.0) > QUAT_NORM_TOLERANCE:
            raise InputError(
                f"{where}: the quaternion ({', '.join(f'{x:g}' for x in q)}) has length {n:.4f}, not 1. "
                "Check the column order (w, x, y, z, scalar first) and that no value was mistyped."
            )
        R = quat_to_R(q)
    elif fmt == "kuka-abc":
        R = kuka_abc_to_R(*v[3:6])
    else:
        R = fanuc_wpr_to_R(*v[3:6])
    return make_T(R, t)


def T_to_pose(T: np.ndarray, fmt: str) -> np.ndarray:
    """The numbers of a pose in ``fmt`` (x, y, z mm, then angles deg or quaternion w,x,y,z)."""
    check_format(fmt)
    T = np.asarray(T, float)
    t = T[:3, 3]
    if fmt in ("xyzquat", "abb-quat"):
        return np.concatenate([t, R_to_quat(T[:3, :3])])
    if fmt == "kuka-abc":
        return np.concatenate([t, R_to_kuka_abc(T[:3, :3])])
    return np.concatenate([t, R_to_fanuc_wpr(T[:3, :3])])


def format_pose(T: np.ndarray, fmt: str, sep: str = ",", decimals: int = 4) -> str:
    """One pose as text ``x,y,z,a,b,c[,d]`` in ``fmt`` (mm, deg or quaternion)."""
    tiny = 0.5 * 10.0**-decimals
    return sep.join(f"{(0.0 if abs(x) < tiny else x):.{decimals}f}" for x in T_to_pose(T, fmt))


# --------------------------------------------------------------------------- CSV
@dataclass
class PoseRow:
    """One row of a pose CSV: the image file name and the flange pose ``T_base_flange`` (mm)."""

    image: str
    T_base_flange: np.ndarray
    line: int


def parse_pose_csv(text: str, fmt: str, source: str = "poses.csv") -> list[PoseRow]:
    """Parse pose-CSV text (header ``image,x,y,z,a,b,c[,d]``) in the convention ``fmt``.

    Blank lines and lines starting with ``#`` are skipped. Raises InputError naming ``source``
    and the line for a missing header, a short row, a non-number or a bad quaternion.
    """
    check_format(fmt)
    need = n_values(fmt)
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError(f"{source}: the pose file is empty. It needs a header row image,x,y,z,a,b,c[,d] and one row per pose.")
    rows = list(csv.reader(io.StringIO("\n".join(ln for _, ln in lines))))
    header = [h.strip().lower() for h in rows[0]]
    expected = ["image", "x", "y", "z", "a", "b", "c", "d"]
    if header[:7] != expected[:7] or (len(header) > 7 and header[7] != "d") or len(header) > 8:
        raise InputError(
            f"{source}, line {lines[0][0]}: the header must be 'image,x,y,z,a,b,c' or 'image,x,y,z,a,b,c,d', "
            f"found '{','.join(rows[0])}'."
        )
    if need == 7 and len(header) < 8:
        raise InputError(
            f"{source}: the {fmt} format needs a quaternion in columns a,b,c,d (w,x,y,z) but the header has no 'd' "
            "column. If the file holds Euler angles, use --pose-format kuka-abc or fanuc-wpr."
        )
    out: list[PoseRow] = []
    seen: dict[str, int] = {}
    for (lineno, _), row in zip(lines[1:], rows[1:]):
        cells = [c.strip() for c in row]
        where = f"{source}, line {lineno}"
        if need == 6 and len(cells) >= 8 and cells[7] != "":
            raise InputError(
                f"{where}: the {fmt} format has three angles (a,b,c) but this row has a fourth value in 'd'. "
                "If the file holds quaternions, use --pose-format xyzquat or abb-quat."
            )
        if len(cells) < need + 1 or any(c == "" for c in cells[1 : need + 1]):
            raise InputError(f"{where}: expected an image name and {need} numbers ({FORMAT_COLUMNS[fmt]}).")
        name = cells[0]
        if name in seen:
            raise InputError(f"{where}: image '{name}' is listed twice (first on line {seen[name]}).")
        seen[name] = lineno
        try:
            vals = [float(c) for c in cells[1 : need + 1]]
        except ValueError:
            raise InputError(f"{where}: '{','.join(cells[1:need + 1])}' are not all numbers.") from None
        out.append(PoseRow(name, pose_to_T(vals, fmt, where), lineno))
    if not out:
        raise InputError(f"{source}: the pose file has a header but no poses.")
    return out


def read_pose_csv(path: str | Path, fmt: str) -> list[PoseRow]:
    """Read a pose CSV file (see ``parse_pose_csv``)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise InputError(f"Cannot read the pose file {path}: {exc.strerror or exc}.") from None
    return parse_pose_csv(text, fmt, source=str(path))


def write_pose_csv_text(rows: list[tuple[str, np.ndarray]], fmt: str) -> str:
    """Pose-CSV text for (image name, T_base_flange) pairs in ``fmt`` (for export and tests)."""
    check_format(fmt)
    header = "image,x,y,z,a,b,c" + (",d" if n_values(fmt) == 7 else "")
    lines = [header] + [f"{name},{format_pose(T, fmt, decimals=6)}" for name, T in rows]
    return "\n".join(lines) + "\n"
