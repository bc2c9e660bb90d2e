"""The full chain from rendered stereo images of the stepped dot target: calibration, plane rules
(missing red dot, half-occluded plane, a plane indexed off by one, unequal counts), the CLIs."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from app.cli import main as cli_main
from core.calib.preset_stereo import PresetStereoCalibration, calibrate_preset_stereo, error_summary
from core.errors import CalibrationError, InputError
from core.sim.dot_planes import DotPlanesScene

N_PLANES, STEP, FIRST = 9, 2.5, -10.0


@pytest.fixture(scope="module")
def scene():
    return DotPlanesScene(first_mm=FIRST, step_mm=STEP, n_planes=N_PLANES, seed=3)


@pytest.fixture(scope="module")
def frames(scene):
    return [scene.render_plane(i) for i in range(N_PLANES)]


@pytest.fixture(scope="module")
def result(scene, frames):
    return calibrate_preset_stereo([f.image for f in frames], [f.right for f in frames], scene.planes_y_mm)


def truth(frame, side):
    return {(int(a), int(b)): np.array([u, v]) for a, b, u, v in frame.meta["truth"][f"dots_{side}"]}


def patch_swap(img, src_uv, dst_uv, r=9):
    """Copy the (2r+1)^2 patch centred at src_uv over dst_uv (integer pixels)."""
    out = img.copy()
    su, sv = (int(round(c)) for c in src_uv)
    du, dv = (int(round(c)) for c in dst_uv)
    out[dv - r:dv + r + 1, du - r:du + r + 1] = img[sv - r:sv + r + 1, su - r:su + r + 1]
    return out


def move_origin(frame, side, to=(1, 0)):
    """The red dot painted black and dot ``to`` painted red: a target whose origin looks shifted."""
    img = frame.image if side == "left" else frame.right
    t = truth(frame, side)
    red = img.copy()
    red = patch_swap(red, t[(0, 0)], t[to])            # red dot appears at ``to``
    red = patch_swap(red, t[(2, 0)], t[(0, 0)])        # a black dot where the red one was
    return red


def test_calibration_from_images_meets_the_bars(scene, result):
    assert [r.status for r in result.planes] == ["used"] * N_PLANES
    cal = result.calibration
    np.testing.assert_allclose(cal.planes_y_mm, scene.planes_y_mm)
    xyz, ul, ur = scene.validation_points(2000, seed=11)
    r = cal.triangulate_ex(ul, ur)
    assert r.valid.mean() > 0.98
    s = error_summary(r.xyz, xyz)
    assert s["max_relative_error_pct"] < 0.6
    assert s["mean_abs_error_mm"] <= 0.02
    v = result.validation
    assert v["method"] == "leave-one-plane-out" and v["mean_abs_error_mm"] < 0.02


def test_indexed_dots_match_truth(frames, result):
    cal = result.calibration
    for p, f in enumerate(frames):
        for side in ("left", "right"):
            t = truth(f, side)
            g = cal.grid(side)[p]
            ib, ia = np.nonzero(np.isfinite(g[..., 0]))
            for b, a in zip(ib + cal.b_min, ia + cal.a_min):
                assert np.linalg.norm(g[b - cal.b_min, a - cal.a_min] - t[(a, b)]) < 0.35


def test_bad_planes_are_refused_or_used_by_rule(scene, frames):
    L = [f.image.copy() for f in frames]
    R = [f.right.copy() for f in frames]
    # plane 2: red dot covered in the right image, and a card over the left ~45 % of the left image
    # (on its own that image would be a partial plane, used where its dots are)
    t = truth(frames[2], "right")
    R[2] = patch_swap(R[2], t[(2, 0)], t[(0, 0)])
    L[2][:, :250] = 60
    # plane 4: a card hides the left ~45 % of both images (cutting through dots)
    L[4][:, :270] = 60
    R[4][:, :270] = 60
    # plane 6: the origin looks one column off (a red sticker on the neighbour, red dot covered)
    L[6] = move_origin(frames[6], "left")
    R[6] = move_origin(frames[6], "right")
    res = calibrate_preset_stereo(L, R, scene.planes_y_mm, validate=False,
                                  sources_left=[f"L/p{i:02d}.png" for i in range(N_PLANES)],
                                  sources_right=[f"R/p{i:02d}.png" for i in range(N_PLANES)])
    st = {r.index: r for r in res.planes}
    assert st[2].status == "refused" and any("red origin" in m for m in st[2].messages)
    assert st[4].status == "partial"
    assert st[6].status == "refused" and any("off the neighbouring planes" in m for m in st[6].messages)
    assert [p for p, r in st.items() if r.status == "used"] == [0, 1, 3, 5, 7, 8]
    # one numbering: people read 1-based "plane N of 9" with y and the file; JSON has the 0-based "index"
    assert res.planes[2].left["status"] == "partial"          # the left image alone was partial ...
    for m in st[2].messages + st[2].left["messages"] + st[6].messages:
        assert "used where dots were found" not in m           # ... but the plane is refused: no message says "used"
    m2 = " ".join(st[2].messages)
    assert "plane 3 of 9 (y = -5.00 mm), R/p02.png: the red origin" in m2
    assert "plane 3 of 9 (y = -5.00 mm), L/p02.png: partial plane" in m2 and "not used" in m2 and "right image" in m2
    assert "plane 7 of 9 (y = +5.00 mm), " in " ".join(st[6].messages)
    assert "used where dots were found" in " ".join(st[4].messages)   # the partial plane that is used says so
    summ = json.loads(json.dumps(res.summary()))
    assert [p["index"] for p in summ["planes_refused"]] == [2, 6] and "plane" not in summ["planes_refused"][0]
    assert summ["planes_refused"][0]["left"] == "L/p02.png" and summ["planes_refused"][0]["y_mm"] == -5.0
    assert [p["index"] for p in summ["planes_partial"]] == [4]
    assert res.calibration.meta["refused_planes"] == [{"index": 2, "y_mm": -5.0}, {"index": 6, "y_mm": 5.0}]
    from app.commands.calibrate_preset_stereo import plane_warnings
    lines = plane_warnings(res.planes)
    assert "warning: plane 3 of 9 (y = -5.00 mm) REFUSED, left out of the calibration; re-take it:" in lines
    assert "warning: plane 5 of 9 (y = +0.00 mm) PARTIAL, used where its dots were found:" in lines
    cal = res.calibration
    assert len(cal.planes_y_mm) == N_PLANES - 2
    # the partial plane's dots are the right ones
    p4 = list(cal.planes_y_mm).index(scene.planes_y_mm[4])
    g = cal.grid_left[p4]
    tr = truth(frames[4], "left")
    ib, ia = np.nonzero(np.isfinite(g[..., 0]))
    assert len(ib) > 50
    for b, a in zip(ib, ia):
        assert np.linalg.norm(g[b, a] - tr[(a + cal.a_min, b + cal.b_min)]) < 0.35
    xyz, ul, ur = scene.validation_points(1000, seed=12)
    s = error_summary(cal.triangulate(ul, ur), xyz)
    assert s["mean_abs_error_mm"] <= 0.02 and s["max_relative_error_pct"] < 0.6


def test_unequal_counts_and_strict_and_gaps(scene, frames):
    L = [f.image for f in frames]
    R = [f.right for f in frames]
    with pytest.raises(InputError, match="9 left images but 8 right images"):
        calibrate_preset_stereo(L, R[:8], scene.planes_y_mm)
    hidden = [patch_swap(f.image, truth(f, "left")[(2, 0)], truth(f, "left")[(0, 0)]) for f in frames[:4]]
    with pytest.raises(CalibrationError, match="strict"):
        calibrate_preset_stereo([hidden[0]] + L[1:3], R[:3], scene.planes_y_mm[:3], strict=True, validate=False)
    with pytest.raises(CalibrationError, match="3 consecutive planes"):
        calibrate_preset_stereo([L[0]] + hidden[1:4] + [L[4]], R[:5], scene.planes_y_mm[:5], validate=False)


def test_cli_calibrate_and_triangulate(scene, frames, tmp_path, capsys):
    dl, dr = tmp_path / "left", tmp_path / "right"
    dl.mkdir()
    dr.mkdir()
    for i, f in enumerate(frames):
        cv2.imwrite(str(dl / f"p{i:02d}.png"), f.image)
        cv2.imwrite(str(dr / f"p{i:02d}.png"), f.right)
    out = tmp_path / "preset.json"
    rc = cli_main(["calibrate", "preset-stereo", "--left", str(dl), "--right", str(dr), "--pitch-mm", "1",
                   "--step-mm", str(STEP), "--first-mm", str(FIRST), "--out", str(out), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["planes_used"] == N_PLANES
    cal = PresetStereoCalibration.load(out)
    np.testing.assert_allclose(cal.planes_y_mm, scene.planes_y_mm)
    # triangulate CLI: u1,v1,u2,v2 in, x_mm,y_mm,z_mm out
    xyz, ul, ur = scene.validation_points(300, seed=13)
    pairs = tmp_path / "pairs.csv"
    np.savetxt(pairs, np.hstack([ul, ur]), delimiter=",", header="u1,v1,u2,v2", comments="", fmt="%.5f")
    xyz_csv = tmp_path / "xyz.csv"
    rc = cli_main(["stereo", "triangulate", "--calibration", str(out), "--pairs", str(pairs), "--out", str(xyz_csv)])
    assert rc == 0
    lines = xyz_csv.read_text().splitlines()
    assert lines[0] == "x_mm,y_mm,z_mm" and len(lines) == 301
    est = np.loadtxt(xyz_csv, delimiter=",", skiprows=1)
    s = error_summary(est, xyz)
    assert s["n_reconstructed"] >= 290 and s["mean_abs_error_mm"] <= 0.02
    # unequal folders: a clear message and exit code 2
    (dr / "p08.png").unlink()
    capsys.readouterr()
    rc = cli_main(["calibrate", "preset-stereo", "--left", str(dl), "--right", str(dr), "--out", str(tmp_path / "x.json")])
    err = capsys.readouterr().err
    assert rc == 2 and "9 images in" in err and "8 in" in err
    assert not (tmp_path / "x.json").exists()
    # malformed pairs file
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b,c\n1,2,3\n")
    rc = cli_main(["stereo", "triangulate", "--calibration", str(out), "--pairs", str(bad), "--out", str(tmp_path / "o.csv")])
    assert rc == 2 and "u1,v1,u2,v2" in capsys.readouterr().err
    bad.write_text("u1,v1,u2,v2\n100,200,nan,300\n1,2,3\n")
    rc = cli_main(["stereo", "triangulate", "--calibration", str(out), "--pairs", str(bad), "--out", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err
    assert rc == 2 and f"{bad}, line 3: 3 value(s)" in err and "usecols" not in err, err


def test_scene_frames_and_truth(scene, frames):
    f = frames[4]
    assert f.is_stereo and f.image.shape == (500, 600, 3) and f.image.dtype == np.uint8
    assert f.meta["stage_y_mm"] == pytest.approx(0.0)
    t = f.meta["truth"]
    assert t["origin_left"] is not None and len(t["dots_left"]) > 300
    json.dumps(f.meta)  # JSON-serialisable
    live = DotPlanesScene(first_mm=FIRST, step_mm=STEP, n_planes=N_PLANES, hold_frames=3)
    assert [live.plane_of(i) for i in range(7)] == [0, 0, 0, 1, 1, 1, 2]


def test_pitch_that_contradicts_the_target_is_refused(tmp_path, capsys):
    """A --pitch-mm that does not match the target definition is refused, not silently applied."""
    from app.cli import main

    left, right = tmp_path / "l", tmp_path / "r"
    left.mkdir()
    right.mkdir()
    out = tmp_path / "preset.json"
    out.write_text("previous")
    rc = main(["calibrate", "preset-stereo", "--left", str(left), "--right", str(right), "--pitch-mm", "2",
               "--out", str(out)])
    assert rc == 2 and "does not match the target" in capsys.readouterr().err
    assert out.read_text() == "previous"
