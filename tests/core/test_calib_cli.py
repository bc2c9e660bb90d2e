"""``weldscope calibrate camera`` and ``weldscope target`` end to end, including bad input."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from app.cli import main
from calibration_targets.spec import find_target
from core.calib.camera_file import load_camera_calibration
from core.camera import CameraModel
from core.sim.board import default_distance_range, random_board_poses, render_board


@pytest.fixture(scope="module")
def sim_folder(tmp_path_factory):
    """12 rendered 640x512 views of a known camera, saved as PNG."""
    d = tmp_path_factory.mktemp("views")
    cam = CameraModel.from_sensor(6.0, 5.2, (640, 512), dist=np.array([-0.18, 0.07, 0, 0, 0]), principal_offset_px=(3, -2))
    spec = find_target("chessboard_9x6_20mm")
    rng = np.random.default_rng(11)
    for k, T in enumerate(random_board_poses(cam, spec, 12, rng, tilt_deg=(15, 45),
                                             distance_mm=default_distance_range(cam, spec, (0.5, 0.85)))):
        img, _ = render_board(cam, T, spec, rng=rng, read_noise_dn=1.5, blur_sigma_px=0.7, background="room")
        cv2.imwrite(str(d / f"view_{k:02d}.png"), img)
    return d, cam


def test_calibrate_sim_folder(sim_folder, tmp_path, capsys):
    folder, cam = sim_folder
    out = tmp_path / "camera.json"
    rc = main(["calibrate", "camera", "--images", str(folder), "--pattern", "chessboard", "--cols", "9", "--rows", "6",
               "--square-mm", "20", "--out", str(out), "--camera-id", "sim-A"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "RMS reprojection error" in text and "wrote" in text
    cal = load_camera_calibration(out, expected_size=(640, 512))
    assert abs(cal.camera.fx - cam.fx) / cam.fx < 0.002
    assert abs(cal.camera.K[0, 2] - cam.K[0, 2]) < 1.5
    assert cal.rms_px < 0.1 and len(cal.views_used) == 12
    # verify on the same kind of views without solving
    rc = main(["calibrate", "camera", "--images", str(folder), "--target", "chessboard_9x6_20mm", "--verify", str(out), "--json"])
    assert rc == 0
    ver = json.loads(capsys.readouterr().out)
    assert ver["rms_px"] < 0.1 and ver["views_failed"] == 0


def _run_fail(args, capsys):
    rc = main(args)
    return rc, capsys.readouterr().err


def test_bad_input_messages_keep_previous_file(sim_folder, tmp_path, capsys):
    folder, _ = sim_folder
    out = tmp_path / "camera.json"
    out.write_text('{"previous": "calibration"}\n')
    before = out.read_bytes()
    base = ["calibrate", "camera", "--pattern", "chessboard", "--cols", "9", "--rows", "6", "--square-mm", "20", "--out", str(out)]

    empty = tmp_path / "empty"
    empty.mkdir()
    rc, err = _run_fail(base + ["--images", str(empty)], capsys)
    assert rc == 2 and "No images" in err and str(empty) in err

    broken = tmp_path / "broken"
    broken.mkdir()
    for p in sorted(folder.iterdir())[:4]:
        (broken / p.name).write_bytes(p.read_bytes())
    (broken / "view_99.png").write_bytes(b"not a png at all")
    rc, err = _run_fail(base + ["--images", str(broken)], capsys)
    assert rc == 2 and "view_99.png" in err and "not a readable image" in err

    mixed = tmp_path / "mixed"
    mixed.mkdir()
    for p in sorted(folder.iterdir())[:4]:
        (mixed / p.name).write_bytes(p.read_bytes())
    cv2.imwrite(str(mixed / "other.png"), np.zeros((480, 640), np.uint8))
    rc, err = _run_fail(base + ["--images", str(mixed)], capsys)
    assert rc == 2 and "other.png is 640x480 px" in err and "640x512" in err

    wrong = ["calibrate", "camera", "--images", str(broken), "--skip-unreadable", "--pattern", "chessboard",
             "--cols", "10", "--rows", "7", "--square-mm", "20", "--out", str(out)]
    rc, err = _run_fail(wrong, capsys)
    assert rc == 2 and "found in only 0 of 5" in err and "view_00.png" in err and "--cols 9 --rows 6" in err
    assert "view_99.png" in err  # the unreadable file is named among the failures

    rc, err = _run_fail(["calibrate", "camera", "--images", str(folder), "--pattern", "chessboard", "--out", str(out)], capsys)
    assert rc == 2 and "inner corners" in err

    assert out.read_bytes() == before
    assert sorted(q.name for q in tmp_path.iterdir() if q.name.startswith(".camera")) == []


def test_real_photos_calibrate(real_data, tmp_path, capsys):
    """Six real 640x480 photos: few views, so the auto model fixes k3 and the tangential terms."""
    out = tmp_path / "real.json"
    rc = main(["calibrate", "camera", "--images", str(real_data / "laser_on_chessboard"), "--target", "chessboard_6x8_40mm",
               "--out", str(out), "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["not_detected"] == {}
    assert doc["distortion_model"] == "radial2"
    assert any("Only" in w for w in doc["warnings"])
    K = np.array(doc["camera_matrix"])
    # the source repository's own values (independent): fx 514.41, fy 685.93, cx 329.84, cy 237.71
    assert abs(K[0, 0] - 514.41) / 514.41 < 0.05 and abs(K[1, 1] - 685.93) / 685.93 < 0.05
    assert abs(K[0, 2] - 329.84) < 15 and abs(K[1, 2] - 237.71) < 15
    assert doc["rms_px"] < 0.5


def test_target_command(tmp_path, capsys):
    assert main(["target", "chessboard", "--cols", "9", "--rows", "6", "--square-mm", "20", "--out", str(tmp_path / "b.pdf"),
                 "--page", "A4"]) == 0
    assert (tmp_path / "b.pdf").read_bytes().startswith(b"%PDF")
    assert main(["target", "charuco_9x6_20mm", "--out", str(tmp_path / "c.svg"), "--save-definition", str(tmp_path / "c.json")]) == 0
    assert "<svg" in (tmp_path / "c.svg").read_text() and find_target(str(tmp_path / "c.json")).kind == "charuco"
    assert main(["target", "acircles", "--cols", "4", "--rows", "11", "--spacing-mm", "20", "--out", str(tmp_path / "a.svg")]) == 0
    assert (tmp_path / "a.svg").read_text().count("<circle") == 44
    capsys.readouterr()
    rc = main(["target", "chessboard", "--cols", "9", "--rows", "6", "--square-mm", "40", "--page", "A4", "--out", str(tmp_path / "x.pdf")])
    assert rc == 2 and "larger page" in capsys.readouterr().err
    assert main(["target", "list"]) == 0 and "chessboard_6x8_40mm" in capsys.readouterr().out


def test_wrong_board_size_is_refused_and_keeps_the_file(real_data, tmp_path, capsys):
    """QA issue 3 (1b): a 4 x 7 sub-grid of the real 6 x 8 board gave fx 19222 (real ~520),
    RMS 2.86 px, exit 0 and replaced good.json. Now: exit 2, named problems, the right size
    suggested, the file untouched; --force saves it and records the problems."""
    out = tmp_path / "good.json"
    out.write_text('{"previous": "calibration"}\n')
    before = out.read_bytes()
    photos = tmp_path / "photos"   # the 3 photos in which the 4 x 7 sub-grid is "found", and one other
    photos.mkdir()
    for n in (0, 1, 3, 4):
        (photos / f"pose_{n}.jpg").write_bytes((real_data / "laser_on_chessboard" / f"pose_{n}.jpg").read_bytes())
    args = ["calibrate", "camera", "--images", str(photos), "--pattern", "chessboard",
            "--cols", "4", "--rows", "7", "--square-mm", "40", "--out", str(out)]
    rc = main(args)
    cap = capsys.readouterr()
    assert rc == 2 and out.read_bytes() == before
    # refused as implausible (since the symmetric corner refinement the sub-grid fits to a
    # lower RMS, so the named problem is the undetermined focal length, not the RMS)
    assert "does not look right" in cap.err and ("RMS reprojection error" in cap.err or "do not determine" in cap.err)
    assert "--cols 6 --rows 8" in cap.err and "is unchanged" in cap.err and "--force" in cap.err
    assert "NOT PLAUSIBLE" in cap.out and "wrote" not in cap.out
    assert main(args + ["--force"]) == 0
    doc = json.loads(out.read_text())
    assert doc["forced"] is True and doc["problems"]
    # the source repository's own fx for this camera is 514.41: the refused solve was far off
    assert abs(doc["camera_matrix"][0][0] - 514.41) / 514.41 > 0.5


def test_unreadable_file_listed_once_and_verify_skips_it(sim_folder, tmp_path, capsys):
    """QA issue 3 (4, 7): the unreadable file was listed twice in the summary; --verify with
    --skip-unreadable stopped at it."""
    folder, cam = sim_folder
    broken = tmp_path / "broken"
    broken.mkdir()
    for p in sorted(folder.iterdir())[:4]:
        (broken / p.name).write_bytes(p.read_bytes())
    (broken / "view_99.png").write_bytes(b"not a png at all")
    base = ["calibrate", "camera", "--images", str(broken), "--skip-unreadable"]
    board = ["--pattern", "chessboard", "--cols", "9", "--rows", "6", "--square-mm", "20"]
    assert main(base + board + ["--no-holdout"]) == 0
    text = capsys.readouterr().out
    listed = [line for line in text.splitlines() if "view_99.png" in line]
    assert len(listed) == 1 and "not a readable image" in listed[0]
    # verify against the simulator's true camera (no solve): the unreadable file is skipped
    truth = tmp_path / "truth.json"
    truth.write_text(json.dumps({"schema_version": 1, "kind": "camera_intrinsics", **cam.to_dict(), "rms_px": 0.0}))
    assert main(base + board + ["--verify", str(truth), "--json"]) == 0
    ver = json.loads(capsys.readouterr().out)
    assert ver["views_failed"] == 1 and "view_99.png" in ver["failed"] and ver["rms_px"] < 0.1
    # (a wrong board size in --verify: test_calib_intrinsics.py::test_verify_skips_unreadable_and_names_failed_views)


def test_too_few_views_are_refused_and_keep_the_file(sim_folder, tmp_path, capsys):
    """QA issue 3 (defect 6): a 3-view calibration replaced a good file with exit 0 and only a
    warning (its cx was 2.2 px and k2 70 % off). Now it is implausible: exit 2, the file is
    untouched, the message says how many views were used and how many are needed; --force
    still saves it with the problem recorded."""
    folder, cam = sim_folder
    few = tmp_path / "few"
    few.mkdir()
    for p in sorted(folder.iterdir())[:3]:
        (few / p.name).write_bytes(p.read_bytes())
    out = tmp_path / "prev.json"
    out.write_text('{"previous": "calibration"}\n')
    before = out.read_bytes()
    args = ["calibrate", "camera", "--images", str(few), "--pattern", "chessboard", "--cols", "9", "--rows", "6",
            "--square-mm", "20", "--out", str(out)]
    rc = main(args)
    cap = capsys.readouterr()
    assert rc == 2 and out.read_bytes() == before
    from core.calib.intrinsics import MIN_PLAUSIBLE_VIEWS

    assert "only 3 views of the board were used" in cap.err and f"at least {MIN_PLAUSIBLE_VIEWS} are needed" in cap.err
    assert "is unchanged" in cap.err and "--force" in cap.err and "wrote" not in cap.out
    assert main(args + ["--force"]) == 0
    doc = json.loads(out.read_text())
    assert doc["forced"] is True and any("only 3 views" in p for p in doc["problems"])
