"""The versioned camera calibration file: round trip, compatibility messages, atomic writes."""
from __future__ import annotations

import json

import numpy as np
import pytest

from calibration_targets.spec import TargetSpec
from core.calib.camera_file import camera_calibration_dict, load_camera_calibration, save_camera_calibration
from core.calib.detect import Detection
from core.calib.intrinsics import calibrate_intrinsics
from core.camera import CameraModel, apply_T
from core.errors import CompatibilityError, InputError
from core.sim.board import random_board_poses


@pytest.fixture(scope="module")
def result():
    cam = CameraModel.from_sensor(8.0, 5.2, (1280, 1024), dist=np.array([-0.2, 0.08, 0, 0, 0]))
    spec = TargetSpec("chessboard", 9, 6, square_mm=20.0)
    rng = np.random.default_rng(1)
    dets = []
    for k, T in enumerate(random_board_poses(cam, spec, 12, rng, tilt_deg=(15, 45))):
        uv = cam.project(apply_T(T, spec.object_points())) + rng.normal(0, 0.05, (54, 2))
        dets.append(Detection(True, uv, spec.object_points(), np.arange(54), cam.size, name=f"img{k}.png"))
    return calibrate_intrinsics(dets, model="standard", camera_id="cam-A"), spec


def test_round_trip_has_every_documented_field(tmp_path, result):
    res, spec = result
    doc = camera_calibration_dict(res, spec.to_dict(), camera_id="cam-A")
    p = save_camera_calibration(tmp_path / "camera.json", doc)
    raw = json.loads(p.read_text())
    for key in ("schema_version", "camera_matrix", "dist_coeffs", "image_size", "rms_px", "per_view_rms_px",
                "std_intrinsics", "views_used", "target", "camera_id", "created", "distortion_model"):
        assert key in raw, key
    assert raw["schema_version"] == 1 and raw["image_size"] == [1280, 1024]
    assert raw["views_used"] == [f"img{k}.png" for k in range(12)]
    cal = load_camera_calibration(p, expected_size=(1280, 1024), expected_camera_id="cam-A")
    assert np.allclose(cal.camera.K, res.camera.K) and np.allclose(cal.camera.dist, res.camera.dist)
    assert cal.rms_px == pytest.approx(res.rms_px) and cal.target["square_mm"] == 20.0
    assert CameraModel.from_dict(raw).size == (1280, 1024)   # the shared loader reads it too


def test_incompatible_files_are_explained(tmp_path, result):
    res, spec = result
    doc = camera_calibration_dict(res, spec.to_dict(), camera_id="cam-A")
    p = save_camera_calibration(tmp_path / "camera.json", doc)
    with pytest.raises(CompatibilityError, match="640x480 px.*1280x1024 px"):
        load_camera_calibration(p, expected_size=(640, 480))
    with pytest.raises(CompatibilityError, match="cam-A.*cam-B"):
        load_camera_calibration(p, expected_camera_id="cam-B")
    newer = dict(doc, schema_version=2)
    (tmp_path / "v2.json").write_text(json.dumps(newer))
    with pytest.raises(CompatibilityError, match="schema_version 2"):
        load_camera_calibration(tmp_path / "v2.json")
    (tmp_path / "cut.json").write_text(p.read_text()[:200])
    with pytest.raises(InputError, match="cut.json"):
        load_camera_calibration(tmp_path / "cut.json")
    with pytest.raises(InputError, match="does not exist"):
        load_camera_calibration(tmp_path / "none.json")


def test_invalid_document_never_replaces_a_good_file(tmp_path, result):
    res, spec = result
    good = save_camera_calibration(tmp_path / "camera.json", camera_calibration_dict(res, spec.to_dict()))
    before = good.read_bytes()
    bad = camera_calibration_dict(res, spec.to_dict())
    bad["camera_matrix"] = [[0, 0, 0], [0, 0, 0], [0, 0, 1]]
    with pytest.raises(InputError):
        save_camera_calibration(good, bad)
    assert good.read_bytes() == before
    assert [q.name for q in tmp_path.iterdir()] == ["camera.json"]  # no temp file left behind


def test_hand_written_file_with_null_figures_loads(tmp_path):
    """A file typed by hand (null residuals) loads; its figures read as NaN."""
    import json
    import math

    from core.calib.camera_file import load_camera_calibration

    p = tmp_path / "cam.json"
    p.write_text(json.dumps({"schema_version": 1, "camera_matrix": [[500, 0, 320], [0, 500, 240], [0, 0, 1]],
                             "dist_coeffs": [0, 0, 0, 0, 0], "image_size": [640, 480], "rms_px": None,
                             "per_view_rms_px": None, "std_intrinsics": None}))
    cal = load_camera_calibration(p)
    assert math.isnan(cal.rms_px) and cal.per_view_rms_px == [] and cal.camera.size == (640, 480)
