"""Hand-eye calibration file: versioned JSON (schema_version 1), documented in docs/hand-eye.md.

Eye-in-hand files hold ``T_flange_cam`` (camera pose on the flange) and ``T_base_board``;
eye-to-hand files hold ``T_base_cam`` and ``T_flange_board``. All transforms are 4x4 row-major
lists in mm, ``T_to_from`` (p_to = T @ p_from). Besides the result: the method, the residuals that
justify it (px, mm, deg), every candidate method's result, the pose count and diversity, the
noise model, the camera identity (checked on load), the inputs, and optionally the torch (TCP)
and the measured laser-line offset behind the torch.
"""
from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from core.calib.hand_eye import HandEyeResult, is_rotation
from core.camera import CameraModel
from core.errors import CompatibilityError, InputError
from core.io.atomic import write_json_atomic

SCHEMA_VERSION = 1
KIND = "hand_eye"


def _names(setup: str) -> tuple[str, str]:
    return ("T_flange_cam", "T_base_board") if setup == "eye-in-hand" else ("T_base_cam", "T_flange_board")


@dataclass
class HandEyeCalibration:
    """A loaded hand-eye calibration (mm)."""

    setup: str
    T_X: np.ndarray  #: T_flange_cam (eye-in-hand) or T_base_cam (eye-to-hand)
    T_Y: np.ndarray  #: T_base_board or T_flange_board
    method: str
    pose_count: int
    residuals: dict
    camera_id: str = ""
    image_size: tuple[int, int] | None = None
    T_flange_tcp: np.ndarray | None = None
    travel_dir_tcp: np.ndarray | None = None
    torch_offset: dict | None = None
    uncertainty: dict | None = None  #: {"position_mm", "rotation_deg", "sigma_mm", "sigma_deg"} (1 sigma), if stored
    acceptable: bool = True  #: False only for a file written with --force despite its problems
    problems: list[str] = field(default_factory=list)
    raw: dict = field(default_factory=dict)

    @property
    def T_flange_cam(self) -> np.ndarray:
        if self.setup != "eye-in-hand":
            raise CompatibilityError("This hand-eye file is eye-to-hand (camera fixed in the cell); it has no T_flange_cam.")
        return self.T_X

    @property
    def T_base_cam(self) -> np.ndarray:
        if self.setup != "eye-to-hand":
            raise CompatibilityError("This hand-eye file is eye-in-hand (camera on the flange); it has no fixed T_base_cam.")
        return self.T_X

    def check_camera(self, camera: CameraModel, what: str = "camera calibration") -> None:
        """CompatibilityError when the file was made for another camera or image size."""
        if self.image_size is not None and tuple(self.image_size) != tuple(camera.size):
            raise CompatibilityError(
                f"The hand-eye calibration was made for {self.image_size[0]}x{self.image_size[1]} px images but the "
                f"{what} is {camera.size[0]}x{camera.size[1]} px. Recalibrate hand-eye with this camera setting."
            )
        if self.camera_id and camera.camera_id and self.camera_id != camera.camera_id:
            raise CompatibilityError(
                f"The hand-eye calibration belongs to camera '{self.camera_id}' but the {what} is for "
                f"'{camera.camera_id}'. Use the matching files or recalibrate hand-eye."
            )


def result_to_dict(
    result: HandEyeResult,
    camera: CameraModel,
    pose_format: str = "",
    inputs: dict[str, Any] | None = None,
    T_flange_tcp: np.ndarray | None = None,
    travel_dir_tcp: np.ndarray | None = None,
    torch_offset: dict | None = None,
) -> dict:
    """The JSON document of a hand-eye result (see docs/hand-eye.md)."""
    nx, ny = _names(result.setup)
    doc: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "kind": KIND,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "setup": result.setup,
        "units": {"length": "mm", "angle": "deg", "transforms": "4x4 row-major, T_to_from (p_to = T p_from)"},
        nx: np.asarray(result.T_X).tolist(),
        ny: np.asarray(result.T_Y).tolist(),
        "method": result.method,
        "pose_count": result.n_poses,
        "residuals": result.residuals.to_dict(),
        "candidates": [
            {
                "method": c.method,
                "ok": c.ok,
                "note": c.note,
                nx: None if c.T_X is None else np.asarray(c.T_X).tolist(),
                "residuals": None if c.residuals is None else c.residuals.to_dict(),
            }
            for c in result.candidates
        ],
        "pose_diversity": result.diversity.to_dict(),
        "noise_model": {
            "image_sigma_px": result.image_sigma_px,
            "pose_sigma_mm": result.pose_sigma_mm,
            "pose_sigma_deg": result.pose_sigma_deg,
        },
        "views": [{"name": n, "pnp_rms_px": float(r)} for n, r in zip(result.view_names, result.pnp_rms_px)],
        "pose_format": pose_format,
        "camera": {"camera_id": camera.camera_id, "image_size": list(camera.size)},
        "inputs": {k: str(v) for k, v in (inputs or {}).items()},
        "notes": list(result.notes),
        "uncertainty": None if result.uncertainty is None else result.uncertainty.to_dict(),
        "position_scale": None if not np.isfinite(result.position_scale) else float(result.position_scale),
        "acceptable": bool(result.acceptable),
        "problems": list(result.problems),
    }
    if T_flange_tcp is not None:
        doc["torch"] = {
            "T_flange_tcp": np.asarray(T_flange_tcp, float).tolist(),
            "travel_dir_tcp": list(map(float, np.asarray(travel_dir_tcp if travel_dir_tcp is not None else (1, 0, 0), float))),
        }
    if torch_offset is not None:
        doc["torch_offset"] = dict(torch_offset)
    return doc


def save_hand_eye(path: str | Path, doc: dict) -> Path:
    """Write a hand-eye document atomically (an existing file is never damaged)."""
    return write_json_atomic(path, doc)


def _matrix(d: dict, key: str, source: str) -> np.ndarray:
    try:
        T = np.asarray(d[key], float)
    except KeyError:
        raise InputError(f"{source}: missing '{key}'.") from None
    except (TypeError, ValueError):
        raise InputError(f"{source}: '{key}' is not a 4x4 matrix of numbers.") from None
    if T.shape != (4, 4) or not np.all(np.isfinite(T)) or not is_rotation(T[:3, :3], 1e-5) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise InputError(f"{source}: '{key}' is not a rigid 4x4 transform (rotation not orthonormal or last row not 0 0 0 1).")
    return T


def parse_hand_eye(d: dict, source: str = "hand-eye file") -> HandEyeCalibration:
    if not isinstance(d, dict):
        raise InputError(f"{source}: expected a JSON object.")
    v = d.get("schema_version")
    if v != SCHEMA_VERSION:
        raise InputError(f"{source}: schema_version {v!r} is not supported (this Weldscope reads {SCHEMA_VERSION}).")
    if d.get("kind", KIND) != KIND:
        raise InputError(f"{source}: this is a '{d.get('kind')}' file, not a hand-eye calibration.")
    setup = d.get("setup", "eye-in-hand")
    if setup not in ("eye-in-hand", "eye-to-hand"):
        raise InputError(f"{source}: unknown setup '{setup}'.")
    nx, ny = _names(setup)
    cam = d.get("camera", {}) or {}
    torch = d.get("torch") or {}
    size = cam.get("image_size")
    return HandEyeCalibration(
        setup=setup,
        T_X=_matrix(d, nx, source),
        T_Y=_matrix(d, ny, source),
        method=str(d.get("method", "")),
        pose_count=int(d.get("pose_count", 0)),
        residuals=dict(d.get("residuals", {})),
        camera_id=str(cam.get("camera_id", "")),
        image_size=tuple(int(x) for x in size) if size else None,
        T_flange_tcp=_matrix(torch, "T_flange_tcp", source) if "T_flange_tcp" in torch else None,
        travel_dir_tcp=np.asarray(torch["travel_dir_tcp"], float) if "travel_dir_tcp" in torch else None,
        torch_offset=d.get("torch_offset"),
        uncertainty=d.get("uncertainty") if isinstance(d.get("uncertainty"), dict) else None,
        acceptable=bool(d.get("acceptable", True)),
        problems=[str(x) for x in d.get("problems", []) or []],
        raw=d,
    )


def load_hand_eye(path: str | Path) -> HandEyeCalibration:
    """Read a hand-eye file; InputError with the file name for a missing, damaged or foreign file."""
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"Hand-eye file {path} does not exist.") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"Hand-eye file {path} cannot be read as JSON: {exc}.") from None
    return parse_hand_eye(d, str(path))
