"""The light-plane calibration file: versioned JSON (documented in docs/laser.md).

``light_plane_dict(fit, camera, ...)`` builds the document, ``save_light_plane`` writes it
atomically (an existing file is only ever replaced by a complete new one) and
``load_light_plane(path, camera=...)`` reads and validates it. Loading with a camera checks that
the plane was calibrated with *this* camera calibration: same camera id, same image size and
the same intrinsics (focal lengths within 0.5 %, principal point within 2 px); otherwise a
CompatibilityError names both and says to recalibrate the light plane.
"""
from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core.camera import CameraModel
from core.errors import CompatibilityError, InputError
from core.io.atomic import write_json_atomic
from core.laser.plane import LightPlane, PlaneFit, PoseObservation

SCHEMA_VERSION = 1
KIND = "light_plane"
FOCAL_TOLERANCE = 0.005
CENTRE_TOLERANCE_PX = 2.0


@dataclass
class LightPlaneCalibration:
    plane: LightPlane
    camera_id: str
    image_size: tuple[int, int]
    camera_intrinsics: dict
    rms_mm: float
    max_mm: float
    warnings: list[str] = field(default_factory=list)
    created: str = ""
    path: Path | None = None
    raw: dict = field(default_factory=dict)


def camera_fingerprint(camera: CameraModel) -> dict:
    return {"fx": camera.fx, "fy": camera.fy, "cx": float(camera.K[0, 2]), "cy": float(camera.K[1, 2]),
            "dist_coeffs": camera.dist.tolist()}


def light_plane_dict(
    fit: PlaneFit,
    camera: CameraModel,
    observations: list[PoseObservation] | None = None,
    target: dict | None = None,
    inputs: dict | None = None,
    camera_file: str | None = None,
) -> dict:
    """The JSON document of a light-plane fit (see docs/laser.md)."""
    poses = []
    for o in observations or []:
        if o.name in fit.rejected:
            continue  # left out of the fit (listed under "rejected_poses")
        pp = next((p for p in fit.per_pose if p["name"] == o.name), {})
        poses.append({"name": o.name, "T_cam_board": np.asarray(o.T_cam_board).tolist(),
                      "reprojection_rms_px": float(o.reprojection_rms_px), "n_points": o.n_points,
                      "n_inliers": pp.get("n_inliers"), "rms_mm": pp.get("rms_mm"), "max_mm": pp.get("max_mm")})
    return {
        "schema_version": SCHEMA_VERSION,
        "kind": KIND,
        "created": _dt.datetime.now(_dt.timezone.utc).astimezone().isoformat(timespec="seconds"),
        "camera_id": camera.camera_id,
        "image_size": [int(camera.size[0]), int(camera.size[1])],
        "camera_intrinsics": camera_fingerprint(camera),
        "camera_file": camera_file,
        "frame": "camera",
        "normal": fit.plane.normal.tolist(),
        "distance_mm": float(fit.plane.distance_mm),
        "equation": "normal . X = distance_mm, X in the camera frame (mm), |normal| = 1, distance_mm > 0",
        "residuals": {"rms_mm": fit.rms_mm, "max_mm": fit.max_mm, "rms_all_points_mm": fit.rms_all_mm,
                      "n_points": fit.n_points, "n_inliers": fit.n_inliers, "per_pose": fit.per_pose},
        "conditioning": {"line_length_mm": fit.spread_mm[0], "line_spread_mm": fit.spread_mm[1],
                         "board_angle_range_deg": fit.board_angle_range_deg,
                         "triangulation_deg": fit.triangulation_deg},
        "poses": poses,
        "rejected_poses": dict(fit.rejected),
        "target": target or {},
        "warnings": list(fit.warnings),
        "units": {"normal": "unit vector, camera frame", "distance_mm": "mm", "residuals": "mm, point to plane",
                  "T_cam_board": "4x4, mm"},
        "inputs": inputs or {},
        "software": "weldscope",
    }


def save_light_plane(path: str | Path, document: dict) -> Path:
    """Validate ``document`` and write it atomically."""
    _validate(document, str(path))
    return write_json_atomic(path, document)


def _validate(d: dict, source: str) -> None:
    if not isinstance(d, dict):
        raise InputError(f"{source}: not a light-plane calibration (expected a JSON object).")
    if d.get("kind") != KIND:
        raise InputError(f"{source} is a '{d.get('kind')}' file, not a light-plane calibration.")
    version = d.get("schema_version")
    if version != SCHEMA_VERSION:
        raise CompatibilityError(f"{source} has schema_version {version}; this Weldscope reads version "
                                 f"{SCHEMA_VERSION}. Recalibrate the light plane or use the matching Weldscope.")
    for key in ("normal", "distance_mm", "image_size", "camera_intrinsics"):
        if key not in d:
            raise InputError(f"{source}: missing '{key}'.")
    n = np.asarray(d["normal"], float).ravel()
    if n.size != 3 or not np.all(np.isfinite(n)) or abs(np.linalg.norm(n) - 1) > 1e-6:
        raise InputError(f"{source}: 'normal' must be a unit 3-vector.")
    if not np.isfinite(float(d["distance_mm"])) or float(d["distance_mm"]) <= 0:
        raise InputError(f"{source}: 'distance_mm' must be a positive number (mm).")


def check_camera(d: dict, camera: CameraModel, source: str) -> None:
    """CompatibilityError when the plane file ``d`` was made with another camera calibration."""
    size = tuple(int(s) for s in d["image_size"])
    if size != camera.size:
        raise CompatibilityError(
            f"{source} was calibrated for {size[0]}x{size[1]} px images but the camera calibration is for "
            f"{camera.size[0]}x{camera.size[1]} px. Use the light plane of this camera, or recalibrate it.")
    cid = d.get("camera_id")
    if cid and camera.camera_id and cid != camera.camera_id:
        raise CompatibilityError(
            f"{source} belongs to camera '{cid}', but the camera calibration is of camera '{camera.camera_id}'. "
            "Use the light plane calibrated with this camera, or recalibrate the light plane.")
    ci = d["camera_intrinsics"]
    df = max(abs(ci["fx"] - camera.fx) / camera.fx, abs(ci["fy"] - camera.fy) / camera.fy)
    dc = max(abs(ci["cx"] - camera.K[0, 2]), abs(ci["cy"] - camera.K[1, 2]))
    if df > FOCAL_TOLERANCE or dc > CENTRE_TOLERANCE_PX:
        raise CompatibilityError(
            f"{source} was calibrated with other camera intrinsics (fx {ci['fx']:.1f} px, cx {ci['cx']:.1f} px) "
            f"than this camera calibration (fx {camera.fx:.1f} px, cx {camera.K[0, 2]:.1f} px): the camera was "
            "recalibrated or this is another camera. Recalibrate the light plane with the current camera calibration.")


def load_light_plane(path: str | Path, camera: CameraModel | None = None) -> LightPlaneCalibration:
    """Read and validate a light-plane file; with ``camera``, check it belongs to that calibration."""
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"Light-plane calibration {path} does not exist. Calibrate the light plane first.") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"Light-plane calibration {path} cannot be read: {exc}.") from None
    _validate(d, str(path))
    if camera is not None:
        check_camera(d, camera, str(path))
    res = d.get("residuals", {})
    return LightPlaneCalibration(
        plane=LightPlane(np.asarray(d["normal"], float), float(d["distance_mm"])),
        camera_id=str(d.get("camera_id", "")),
        image_size=tuple(int(s) for s in d["image_size"]),  # type: ignore[arg-type]
        camera_intrinsics=dict(d["camera_intrinsics"]),
        rms_mm=float(res.get("rms_mm", float("nan"))),
        max_mm=float(res.get("max_mm", float("nan"))),
        warnings=list(d.get("warnings", [])),
        created=str(d.get("created", "")),
        path=path,
        raw=d,
    )
