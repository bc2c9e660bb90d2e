"""The camera calibration file: versioned JSON (format documented in docs/calibration-files.md).

``camera_calibration_dict(result, ...)`` builds the document, ``save_camera_calibration`` writes
it atomically (an existing file is replaced only by a complete new one) and refuses a document
whose solve was implausible (``problems`` not empty) unless it was built with ``forced=True``, and
``load_camera_calibration(path, expected_size=...)`` reads and validates it, raising
``CompatibilityError`` naming both sizes when the file was made for another resolution.

The top-level ``camera_matrix``, ``dist_coeffs``, ``image_size`` and ``camera_id`` keys are
exactly ``core.camera.CameraModel.to_dict()``, so ``CameraModel.from_dict`` reads the file too.
"""
from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core.camera import CameraModel
from core.errors import CalibrationError, CompatibilityError, InputError
from core.io.atomic import write_json_atomic

SCHEMA_VERSION = 1
KIND = "camera_intrinsics"


@dataclass
class CameraCalibration:
    """A loaded camera calibration: the model plus the evidence stored with it."""

    camera: CameraModel
    rms_px: float
    per_view_rms_px: list[float]
    std_intrinsics: dict[str, float]
    views_used: list[str]
    target: dict
    created: str
    distortion_model: str = "standard"
    holdout_rms_px: float | None = None
    views_rejected: list[dict] = field(default_factory=list)
    path: Path | None = None
    raw: dict = field(default_factory=dict)


def camera_calibration_dict(
    result,
    target: dict,
    camera_id: str | None = None,
    inputs: dict | None = None,
    forced: bool = False,
) -> dict:
    """The JSON document for an ``IntrinsicsResult`` (see docs/calibration-files.md).

    ``forced``: the technician chose to keep an implausible result (``result.problems``); the
    file records it, and ``save_camera_calibration`` refuses such a document otherwise."""
    cam = result.camera
    d = {
        "schema_version": SCHEMA_VERSION,
        "kind": KIND,
        "camera_id": camera_id or cam.camera_id,
        "created": _dt.datetime.now(_dt.timezone.utc).astimezone().isoformat(timespec="seconds"),
        "image_size": [int(cam.size[0]), int(cam.size[1])],
        "camera_matrix": np.asarray(cam.K, float).tolist(),
        "dist_coeffs": np.asarray(cam.dist, float).tolist(),
        "distortion_model": result.model,
        "rms_px": float(result.rms_px),
        "holdout_rms_px": None if result.holdout_rms_px is None else float(result.holdout_rms_px),
        "per_view_rms_px": [float(v) for v in result.per_view_rms_px],
        "std_intrinsics": {k: float(v) for k, v in result.std_intrinsics.items()},
        "views_used": list(result.views_used),
        "views_rejected": [{"view": v.name, "rms_px": None if not np.isfinite(v.rms_px) else float(v.rms_px),
                            "reason": v.reason} for v in result.rejected],
        "target": dict(target),
        "coverage_fraction": float(result.coverage_fraction),
        "max_tilt_deg": float(result.max_tilt_deg),
        "warnings": list(result.warnings),
        "problems": list(getattr(result, "problems", []) or []),
        "forced": bool(forced and getattr(result, "problems", None)),
        "units": {"camera_matrix": "px", "dist_coeffs": "OpenCV (k1, k2, p1, p2, k3[, k4, k5, k6]), unitless",
                  "image_size": "px [width, height]", "rms_px": "px", "target": "mm"},
        "inputs": inputs or {},
        "software": "weldscope",
    }
    return d


def save_camera_calibration(path: str | Path, document: dict) -> Path:
    """Validate ``document`` and write it atomically to ``path``.

    Raises CalibrationError (nothing written, an existing file untouched) when the document
    lists plausibility ``problems`` and was not built with ``forced=True``."""
    _validate(document, str(path))
    problems = document.get("problems") or []
    if problems and not document.get("forced"):
        raise CalibrationError(
            f"Not saved to {path}: the calibration does not look right: " + "; ".join(str(p) for p in problems)
            + f" {Path(path).name} was left unchanged. Recalibrate with the right target, or save with --force "
            "(CLI) to keep it anyway.")
    return write_json_atomic(path, document)


def _validate(d: dict, source: str) -> None:
    if not isinstance(d, dict):
        raise InputError(f"{source}: not a camera calibration (expected a JSON object).")
    if d.get("kind", KIND) != KIND:
        raise InputError(f"{source} is a '{d.get('kind')}' calibration, not a camera calibration.")
    version = d.get("schema_version")
    if version is None:
        raise InputError(f"{source}: no schema_version; this is not a Weldscope camera calibration file.")
    if version != SCHEMA_VERSION:
        raise CompatibilityError(
            f"{source} has schema_version {version}; this Weldscope reads version {SCHEMA_VERSION}. "
            "Recalibrate or use the matching Weldscope version.")
    for key in ("camera_matrix", "dist_coeffs", "image_size"):
        if key not in d:
            raise InputError(f"{source}: missing '{key}'.")
    K = np.asarray(d["camera_matrix"], float)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(f"{source}: camera_matrix must be a 3x3 matrix with positive focal lengths.")
    dist = np.asarray(d["dist_coeffs"], float).ravel()
    if dist.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(dist)):
        raise InputError(f"{source}: dist_coeffs must hold 4, 5, 8, 12 or 14 finite numbers.")
    size = d["image_size"]
    if not (isinstance(size, (list, tuple)) and len(size) == 2 and all(int(s) > 0 for s in size)):
        raise InputError(f"{source}: image_size must be [width, height] in px.")


def load_camera_calibration(
    path: str | Path,
    expected_size: tuple[int, int] | None = None,
    expected_camera_id: str | None = None,
) -> CameraCalibration:
    """Read and validate a camera calibration file.

    Raises InputError (missing/damaged file), CompatibilityError (other schema version, image
    size or camera id than expected; the message names both).
    """
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"Camera calibration {path} does not exist. Calibrate the camera first.") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"Camera calibration {path} cannot be read: {exc}.") from None
    _validate(d, str(path))
    cam = CameraModel.from_dict(d)
    if expected_size is not None:
        cam.check_size(tuple(expected_size), what="image")
    if expected_camera_id is not None and d.get("camera_id") not in (None, "", expected_camera_id):
        raise CompatibilityError(
            f"{path} was made for camera '{d.get('camera_id')}', but this is camera '{expected_camera_id}'. "
            "Use the calibration of this camera, or recalibrate.")
    def num(v) -> float:  # absent or null figures (a hand-written file) read as NaN, not a crash
        try:
            return float(v)
        except (TypeError, ValueError):
            return float("nan")

    return CameraCalibration(
        camera=cam,
        rms_px=num(d.get("rms_px")),
        per_view_rms_px=[num(v) for v in d.get("per_view_rms_px") or []],
        std_intrinsics={k: num(v) for k, v in (d.get("std_intrinsics") or {}).items()},
        views_used=list(d.get("views_used", [])),
        target=dict(d.get("target", {})),
        created=str(d.get("created", "")),
        distortion_model=str(d.get("distortion_model", "standard")),
        holdout_rms_px=d.get("holdout_rms_px"),
        views_rejected=list(d.get("views_rejected", [])),
        path=path,
        raw=d,
    )
