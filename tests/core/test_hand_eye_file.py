"""Hand-eye file (versioned JSON) and the ``weldscope calibrate hand-eye`` command end to end."""
from __future__ import annotations

import json

import numpy as np
import pytest

from core.calib import hand_eye as he
from core.calib.hand_eye_file import load_hand_eye, parse_hand_eye, result_to_dict, save_hand_eye
from core.camera import CameraModel
from core.errors import CompatibilityError, InputError
from core.sim.hand_eye_scene import corner_observations, make_hand_eye_scene


@pytest.fixture(scope="module")
def result_and_scene():
    scene = make_hand_eye_scene(seed=7, supersample=1)
    Tb, img, obj = corner_observations(scene, 0.05, np.random.default_rng(7))
    res = he.calibrate_hand_eye(Tb, [he.BoardView(i, o) for i, o in zip(img, obj)], scene.camera)
    return res, scene


def test_round_trip(tmp_path, result_and_scene):
    res, scene = result_and_scene
    doc = result_to_dict(res, scene.camera, pose_format="kuka-abc", inputs={"poses": "p.csv"},
                         T_flange_tcp=scene.robot.T_flange_tcp, torch_offset={"behind_mm": 20.0})
    p = save_hand_eye(tmp_path / "he.json", doc)
    raw = json.loads(p.read_text())
    assert raw["schema_version"] == 1 and raw["kind"] == "hand_eye" and raw["pose_count"] == 12
    assert len(raw["candidates"]) == 6 and raw["method"].startswith("refined")
    assert {"rms_px", "rms_mm", "rms_deg"} <= set(raw["residuals"])
    cal = load_hand_eye(p)
    np.testing.assert_allclose(cal.T_flange_cam, res.T_flange_cam)
    np.testing.assert_allclose(cal.T_flange_tcp, scene.robot.T_flange_tcp)
    assert cal.torch_offset["behind_mm"] == 20.0
    cal.check_camera(scene.camera)
    with pytest.raises(CompatibilityError, match="eye-in-hand"):
        cal.T_base_cam


def test_compatibility_and_damage(tmp_path, result_and_scene):
    res, scene = result_and_scene
    doc = result_to_dict(res, scene.camera)
    cal = parse_hand_eye(doc)
    other = CameraModel.from_sensor(size=(640, 480), camera_id=scene.camera.camera_id)
    with pytest.raises(CompatibilityError, match="1280x1024 px.*640x480 px"):
        cal.check_camera(other)
    with pytest.raises(CompatibilityError, match="belongs to camera 'sim-cam-0'"):
        cal.check_camera(CameraModel(scene.camera.K, scene.camera.dist, scene.camera.size, "cam-B"))
    bad = dict(doc, T_flange_cam=(np.eye(4) * 2).tolist())
    with pytest.raises(InputError, match="not a rigid 4x4 transform"):
        parse_hand_eye(bad, "x.json")
    with pytest.raises(InputError, match="schema_version 9"):
        parse_hand_eye(dict(doc, schema_version=9), "x.json")
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(InputError, match="broken.json cannot be read"):
        load_hand_eye(tmp_path / "broken.json")


def test_cli_end_to_end_on_a_rendered_session(tmp_path, capsys):
    """Render a session (12 images + poses.csv in KUKA ABC), calibrate through the CLI, check against truth."""
    from app.cli import main
    from app.commands.calibrate_hand_eye import write_simulated_session

    out = tmp_path / "handeye.json"
    s = write_simulated_session(tmp_path / "sess", "kuka-abc", seed=0, supersample=1)
    rc = main(["calibrate", "hand-eye", "--camera", str(s["camera"]), "--images", str(s["images"]), "--poses",
               str(s["poses"]), "--pose-format", "kuka-abc", "--tcp", "0,0,350,0,0,0", "--out", str(out), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["pose_count"] == 12 and summary["method"].startswith("refined")
    truth = json.loads((tmp_path / "sess" / "truth.json").read_text())
    cal = load_hand_eye(out)
    rot, trans = he.transform_error(cal.T_flange_cam, np.asarray(truth["T_flange_cam"]))
    assert rot <= 0.05 and trans <= 0.2, (rot, trans)
    np.testing.assert_allclose(cal.T_flange_tcp[:3, 3], [0, 0, 350])

    # The same session read with the wrong convention is caught by the residuals.
    rc = main(["calibrate", "hand-eye", "--camera", str(tmp_path / "sess" / "camera.json"), "--images",
               str(tmp_path / "sess"), "--poses", str(tmp_path / "sess" / "poses.csv"), "--pose-format", "fanuc-wpr",
               "--out", str(tmp_path / "wrong.json")])
    err = capsys.readouterr().err
    assert rc == 2 and "Nothing was written" in err and "--pose-format" in err and "fanuc-wpr" in err
    assert not (tmp_path / "wrong.json").exists()


def test_cli_errors_name_the_file(tmp_path, capsys):
    from app.cli import main

    (tmp_path / "imgs").mkdir()
    (tmp_path / "poses.csv").write_text("image,x,y,z,a,b,c\nmissing.png,0,0,0,0,0,0\n")
    cam = CameraModel.paper_default()
    (tmp_path / "camera.json").write_text(json.dumps({"schema_version": 1, "kind": "camera_intrinsics", **cam.to_dict()}))
    rc = main(["calibrate", "hand-eye", "--camera", str(tmp_path / "camera.json"), "--images", str(tmp_path / "imgs"),
               "--poses", str(tmp_path / "poses.csv"), "--pose-format", "kuka-abc", "--out", str(tmp_path / "o.json")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "missing.png" in err and "poses.csv, line 2" in err
    assert not (tmp_path / "o.json").exists()
