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


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A rendered session (12 images + poses.csv in KUKA ABC, camera.json, truth.json), shared by the CLI tests."""
    from app.commands.calibrate_hand_eye import write_simulated_session

    return write_simulated_session(tmp_path_factory.mktemp("he") / "sess", "kuka-abc", seed=0, supersample=1)


def _cli(session, out, *extra, poses=None, images=None):
    from app.cli import main

    return main(["calibrate", "hand-eye", "--camera", str(session["camera"]), "--images", str(images or session["images"]),
                 "--poses", str(poses or session["poses"]), "--pose-format", "kuka-abc", "--out", str(out), *extra])


def test_cli_end_to_end_on_a_rendered_session(tmp_path, capsys, session):
    """Calibrate the rendered session through the CLI, check against truth."""
    out = tmp_path / "handeye.json"
    rc = _cli(session, out, "--tcp", "0,0,350,0,0,0", "--json")
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["pose_count"] == 12 and summary["method"].startswith("refined")
    assert summary["acceptable"] and summary["problems"] == []
    truth = json.loads(session["truth"].read_text())
    cal = load_hand_eye(out)
    rot, trans = he.transform_error(cal.T_flange_cam, np.asarray(truth["T_flange_cam"]))
    assert rot <= 0.05 and trans <= 0.2, (rot, trans)
    np.testing.assert_allclose(cal.T_flange_tcp[:3, 3], [0, 0, 350])
    # The stated uncertainty is stored and of the size of the actual error (ground truth).
    assert cal.acceptable and 0.03 < cal.uncertainty["position_mm"] < 0.2 and trans < 4 * cal.uncertainty["position_mm"]
    assert cal.raw["position_scale"] == pytest.approx(1.0, abs=0.03)


def test_cli_wrong_convention_refused_and_force_marks_it(tmp_path, capsys, session):
    from app.cli import main

    # The same session read with the wrong convention is caught by the residuals.
    args = ["calibrate", "hand-eye", "--camera", str(session["camera"]), "--images", str(session["images"]), "--poses",
            str(session["poses"]), "--pose-format", "fanuc-wpr", "--out", str(tmp_path / "wrong.json")]
    rc = main(args)
    cap = capsys.readouterr()
    err = cap.err
    assert rc == 2 and "Nothing was written" in err and "--pose-format" in err and "fanuc-wpr" in err
    assert not (tmp_path / "wrong.json").exists()
    assert "[ERROR" not in err + cap.out  # no OpenCV log lines, our own words only
    # --force writes it, marked as not trustworthy in the file.
    assert main(args + ["--force"]) == 0
    assert "NOT TRUSTWORTHY" in capsys.readouterr().out
    cal = load_hand_eye(tmp_path / "wrong.json")
    assert not cal.acceptable and cal.problems and "10x" in cal.problems[0]


def test_cli_refuses_positions_in_metres(tmp_path, capsys, session):
    """QA defect 1: x, y, z in metres gave rc 0 and a file 500 mm off; now refused, nothing written."""
    from core.calib.robot_poses import read_pose_csv, write_pose_csv_text

    rows = read_pose_csv(session["poses"], "kuka-abc")
    scaled = []
    for r in rows:
        T = np.array(r.T_base_flange)
        T[:3, 3] /= 1000.0
        scaled.append((r.image, T))
    poses_m = tmp_path / "poses_m.csv"
    poses_m.write_text(write_pose_csv_text(scaled, "kuka-abc"))
    out = tmp_path / "x.json"
    assert _cli(session, out, poses=poses_m) == 2
    err = capsys.readouterr().err
    assert "look like metres" in err and "mm" in err
    assert not out.exists()


def test_cli_out_folder_and_board_not_found(tmp_path, capsys, session):
    import shutil

    import cv2

    # --out pointing at a folder: refused up front with a message (was an IsADirectoryError traceback).
    assert _cli(session, tmp_path) == 2
    assert "is a folder" in capsys.readouterr().err
    # 3 of 7 images blank: the message says how many were skipped and the real minimum (QA: 8 of 12 blank
    # gave "Too few poses: 4 captured ... capture 1 more" and a check of "< 3" with a message saying 5).
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    lines = session["poses"].read_text().splitlines()
    header = next(k for k, line in enumerate(lines) if line.startswith("image,"))
    (imgs / "poses.csv").write_text("\n".join(lines[: header + 8]) + "\n")
    for k in range(1, 8):
        name = f"pose_{k:02d}.png"
        if k <= 4:
            shutil.copy(session["images"] / name, imgs / name)
        else:
            cv2.imwrite(str(imgs / name), np.full((1024, 1280), 90, np.uint8))
    assert _cli(session, tmp_path / "o.json", images=imgs, poses=imgs / "poses.csv") == 2
    err = capsys.readouterr().err
    assert "found in only 4 of the 7 images" in err and "3 skipped" in err and "at least 5" in err
    assert "pose_05.png: board not found" in err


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


def test_cli_simulates_and_calibrates_eye_to_hand(tmp_path, capsys):
    """QA minor: --simulate refused eye-to-hand. A fixed camera watching a board on the flange."""
    from app.cli import main
    from app.commands.calibrate_hand_eye import write_simulated_session

    s = write_simulated_session(tmp_path / "e2h", "fanuc-wpr", seed=2, n_poses=8, setup="eye-to-hand", supersample=1)
    out = tmp_path / "e2h.json"
    rc = main(["calibrate", "hand-eye", "--camera", str(s["camera"]), "--images", str(s["images"]), "--poses",
               str(s["poses"]), "--pose-format", "fanuc-wpr", "--setup", "eye-to-hand", "--out", str(out), "--json"])
    assert rc == 0, capsys.readouterr().err
    truth = json.loads(s["truth"].read_text())
    cal = load_hand_eye(out)
    assert cal.setup == "eye-to-hand"
    rot, trans = he.transform_error(cal.T_base_cam, np.asarray(truth["T_base_cam"]))
    assert rot <= 0.05 and trans <= 0.5, (rot, trans)
    rot, trans = he.transform_error(cal.T_Y, np.asarray(truth["T_flange_board"]))
    assert rot <= 0.1 and trans <= 0.5, (rot, trans)
