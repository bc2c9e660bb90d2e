"""The whole pair -> PoolResult on simulated pairs against the simulator's truth (the issue's
bars: tracer heights <= 0.05 mm and <= 4 %, inlier rate >= 12 %), the technician's error cases
(wrong dot pitch, swapped or duplicated pair, unreadable files, outputs over each other), and
the ``weldscope pool`` command line."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from core.errors import CompatibilityError, InputError
from core.sim.stereo_rig import default_rig
from core.sim.weld_pool import WeldPoolScene, ideal_preset_calibration
from core.stereo.pipeline import NoSurfaceError, PairOrderError, PoolConfig, PoolReconstructor
from core.stereo.triangulate import PresetTriangulator


@pytest.fixture(scope="module")
def sim():
    sc = WeldPoolScene(seed=1, supersample=1)
    cal = ideal_preset_calibration(sc.rig)
    frames = [sc.render(i) for i in (0, 90)]
    rec = PoolReconstructor(PresetTriangulator(cal))
    results = [rec.reconstruct(f.image, f.right) for f in frames]
    yield sc, cal, frames, rec, results
    rec.close()


def test_tracer_heights_meet_the_bar(sim):
    sc, cal, frames, rec, results = sim
    for f, r in zip(frames, results):
        T = np.asarray(f.meta["truth"]["tracers_mm"])
        z = r.surface.at(T[:, 0], T[:, 1])
        err = np.abs(z - T[:, 2])
        assert np.all(np.isfinite(err))
        assert err.max() <= 0.05, err
        assert (err / np.abs(T[:, 2])).max() <= 0.04, err / np.abs(T[:, 2])


def test_surface_measures_and_counts(sim):
    sc, cal, frames, rec, results = sim
    for f, r in zip(frames, results):
        t = f.meta["truth"]
        assert r.inlier_rate >= 0.12 and r.inliers >= 50
        assert r.points > 300 and len(r.xyz_mm) == r.points
        assert abs(r.depth_mm - t["depth_mm"]) < 0.08
        assert abs(r.width_mm - t["width_mm"]) < 0.08 * t["width_mm"]
        assert abs(r.length_mm - t["length_mm"]) < 0.08 * t["length_mm"]
        assert abs(r.surface.symmetry_y_mm - t["symmetry_y_mm"]) < 0.15
        # every point of the cloud lies on the true surface (median) and few stray
        e = np.abs(r.xyz_mm[:, 2] - sc.height(r.xyz_mm[:, 0], r.xyz_mm[:, 1], f.index))
        assert np.median(e) < 0.01 and np.mean(e > 0.1) < 0.02
        assert set(r.stage_seconds) >= {"preprocess", "detect", "describe", "match", "ransac", "triangulate", "surface"}
        s = r.summary()
        assert list(s) == ["matches", "inliers", "inlier_rate", "points", "depth_mm", "width_mm", "length_mm", "seconds",
                           "warnings"]
        assert s["warnings"] == [] and r.messages == []       # a correct calibration and pool: no warning
        # CPU time per stage and for the pair (process time of all threads)
        assert set(r.stage_cpu_seconds) >= {"detect", "surface"} and 0 < r.cpu_seconds


def test_paper_pure_path_without_guided_stage(sim):
    sc, cal, frames, rec, _ = sim
    plain = PoolReconstructor(PresetTriangulator(cal), PoolConfig(guided=False, threads=False))
    r = plain.reconstruct(frames[0].image, frames[0].right)
    plain.close()
    assert np.all(r.point_source == 1) and r.points <= r.inliers


def test_images_of_different_sizes(sim):
    sc, cal, frames, rec, _ = sim
    with pytest.raises(InputError, match="600x500 px but the right image is 600x400"):
        rec.reconstruct(frames[0].image, frames[0].right[:400])
    small = cv2.resize(frames[0].image, (300, 250))
    with pytest.raises(CompatibilityError, match="made for 600x500"):
        rec.reconstruct(small, small)


def test_calibration_of_another_rig_is_refused(sim):
    sc, cal, frames, rec, _ = sim
    other = PoolReconstructor(PresetTriangulator(ideal_preset_calibration(default_rig(230, 100, 38))))
    with pytest.raises((CompatibilityError, NoSurfaceError), match="calibration"):
        other.reconstruct(frames[0].image, frames[0].right)
    other.close()


def test_pair_without_texture_invents_no_surface(sim):
    sc, cal, frames, rec, _ = sim
    flat = WeldPoolScene(seed=1, supersample=1, texture=False).render(0)
    with pytest.raises(NoSurfaceError, match="No surface was reconstructed"):
        rec.reconstruct(flat.image, flat.right)
    with pytest.raises(NoSurfaceError, match="no usable texture"):
        rec.reconstruct(np.zeros((500, 600, 3), np.uint8), np.zeros((500, 600, 3), np.uint8))


def test_cli_writes_surface_points_and_json(sim, tmp_path, capsys):
    from app.cli import main
    from core.stereo.pool_files import read_surface_ply

    sc, cal, frames, rec, results = sim
    f = frames[0]
    cal.save(tmp_path / "preset.json")
    cv2.imwrite(str(tmp_path / "L.png"), f.image)
    cv2.imwrite(str(tmp_path / "R.png"), f.right)
    argv = ["pool", "--calibration", str(tmp_path / "preset.json"), "--left", str(tmp_path / "L.png"),
            "--right", str(tmp_path / "R.png"), "--out", str(tmp_path / "surface.ply"),
            "--points-out", str(tmp_path / "xyz.csv"), "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["matches", "inliers", "inlier_rate", "points", "depth_mm", "width_mm", "length_mm", "seconds",
                         "warnings"]
    assert out["warnings"] == []
    assert abs(out["depth_mm"] - f.meta["truth"]["depth_mm"]) < 0.08
    assert out["inliers"] <= out["matches"] and out["inlier_rate"] == pytest.approx(out["inliers"] / out["matches"], abs=1e-3)
    lines = (tmp_path / "xyz.csv").read_text().splitlines()
    assert lines[0] == "x_mm,y_mm,z_mm" and len(lines) == out["points"] + 1
    xyz = np.loadtxt(lines[1:], delimiter=",")
    assert np.median(np.abs(xyz[:, 2] - sc.height(xyz[:, 0], xyz[:, 1], f.index))) < 0.01
    V, F, comp = read_surface_ply(tmp_path / "surface.ply")
    assert len(V) > 500 and F.max() < len(V) and len(comp) == len(V)
    assert "schema_version 1" in (tmp_path / "surface.ply").read_text()[:200]
    # errors: a missing image, a pair of different sizes -> exit code 2 and a message
    cv2.imwrite(str(tmp_path / "R_small.png"), f.right[:400])
    bad = argv.copy()
    bad[bad.index(str(tmp_path / "R.png"))] = str(tmp_path / "R_small.png")
    assert main(bad) == 2
    assert "right image" in capsys.readouterr().err
    bad[bad.index(str(tmp_path / "L.png"))] = str(tmp_path / "nope.png")
    assert main(bad) == 2
    assert "does not exist" in capsys.readouterr().err


def _wrong_pitch(cal, factor: float = 2.0, target_record: bool = True):
    """The same dots, but the lookup told the target has ``factor`` x its pitch (the QA's
    ``--pitch-mm 2`` on the 1 mm target)."""
    from core.calib.preset_stereo import PresetStereoCalibration

    meta = {"target": {"name": "dot_matrix_1mm", "pitch_mm": factor * cal.pitch_mm}} if target_record else {}
    return PresetStereoCalibration(cal.planes_y_mm, factor * cal.pitch_mm, cal.a_min, cal.b_min, cal.grid_left,
                                   cal.grid_right, cal.image_size, cal.camera_ids, meta)


def test_a_wrong_dot_pitch_is_never_silent(sim, tmp_path, capsys):
    from app.cli import main

    sc, cal, frames, rec, results = sim
    f = frames[0]
    t = f.meta["truth"]
    bad = PoolReconstructor(PresetTriangulator(_wrong_pitch(cal), "pitch2.json"))
    r = bad.reconstruct(f.image, f.right)
    bad.close()
    # the truth shows the damage: twice too deep and too long (the stage axis, y, keeps its scale)
    assert r.depth_mm > 1.8 * t["depth_mm"] and r.length_mm > 1.8 * t["length_mm"]
    text = " ".join(r.messages)
    assert "'dot_matrix_1mm' (a 1 mm dot matrix) but uses a dot pitch of 2 mm" in text
    assert "geometrically inconsistent" in text and "fit a pitch of 1.00 mm" in text
    assert "implausible for a GMAW weld pool" in text and "depth/width" in text
    assert r.summary()["warnings"] == r.messages
    # without a target record the geometry still gives it away (square pixels need pitch 1 mm)
    geo = PoolReconstructor(PresetTriangulator(_wrong_pitch(cal, 1.5, target_record=False)), PoolConfig(threads=False))
    assert len(geo.calibration_warnings) == 1 and "fit a pitch of 1.00 mm" in geo.calibration_warnings[0]
    geo.close()
    # the command line: in the JSON and on stderr
    _wrong_pitch(cal).save(tmp_path / "pitch2.json")
    cv2.imwrite(str(tmp_path / "L.png"), f.image)
    cv2.imwrite(str(tmp_path / "R.png"), f.right)
    argv = ["pool", "--calibration", str(tmp_path / "pitch2.json"), "--left", str(tmp_path / "L.png"),
            "--right", str(tmp_path / "R.png"), "--out", str(tmp_path / "s.ply"), "--json"]
    assert main(argv) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert len(out["warnings"]) == 3 and cap.err.count("WARNING") == 3 and "dot pitch" in cap.err
    # the limits are configurable: a pool accepted as genuine gets no plausibility warning
    argv += ["--limit", "depth_to_width=:0.5", "--limit", "length_to_width=0.5:4"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["warnings"]) == 2 and not any("implausible" in m for m in out["warnings"])
    assert main(argv + ["--limit", "depth=1"]) == 2
    assert "NAME=LO:HI" in capsys.readouterr().err


def test_swapped_or_duplicated_pair_is_named(sim):
    sc, cal, frames, rec, _ = sim
    f = frames[0]
    with pytest.raises(PairOrderError, match="left and right images look swapped"):
        rec.reconstruct(f.right, f.image)
    with pytest.raises(PairOrderError, match="are the same picture"):
        rec.reconstruct(f.image, f.image.copy())
    # a textureless pair is still called that, not a duplicate
    with pytest.raises(NoSurfaceError, match="no usable texture"):
        rec.reconstruct(np.zeros((500, 600, 3), np.uint8), np.zeros((500, 600, 3), np.uint8))


def test_cli_protects_its_files_and_speaks_plainly(sim, tmp_path, capfd):
    from app.cli import main

    sc, cal, frames, rec, _ = sim
    f = frames[0]
    cal.save(tmp_path / "preset.json")
    cv2.imwrite(str(tmp_path / "L.png"), f.image)
    cv2.imwrite(str(tmp_path / "R.png"), f.right)
    (tmp_path / "same.ply").write_text("old surface\n")
    base = ["pool", "--calibration", str(tmp_path / "preset.json"), "--left", str(tmp_path / "L.png"),
            "--right", str(tmp_path / "R.png")]
    # --out and --points-out naming the same file (however spelled): refused, nothing written
    assert main(base + ["--out", str(tmp_path / "same.ply"), "--points-out", str(tmp_path / "." / "same.ply")]) == 2
    assert "--out and --points-out both name" in capfd.readouterr().err
    assert (tmp_path / "same.ply").read_text() == "old surface\n"
    left_before = (tmp_path / "L.png").read_bytes()
    assert main(base + ["--out", str(tmp_path / "s.ply"), "--points-out", str(tmp_path / "L.png")]) == 2
    assert "is the left image file" in capfd.readouterr().err
    assert (tmp_path / "L.png").read_bytes() == left_before
    # a calibration for other images: named once, no "calibration 'calibration ...'"
    cv2.imwrite(str(tmp_path / "Ls.png"), cv2.resize(f.image, (300, 250)))
    cv2.imwrite(str(tmp_path / "Rs.png"), cv2.resize(f.right, (300, 250)))
    small = base.copy()
    small[small.index(str(tmp_path / "L.png"))] = str(tmp_path / "Ls.png")
    small[small.index(str(tmp_path / "R.png"))] = str(tmp_path / "Rs.png")
    assert main(small + ["--out", str(tmp_path / "s.ply")]) == 2
    err = capfd.readouterr().err
    assert f"the stereo calibration '{tmp_path / 'preset.json'}' was made for 600x500" in err
    assert "'calibration " not in err
    # a truncated PNG (libpng: "Read Error") and garbage (OpenCV: "IHDR chunk shall be first"):
    # one clean message each, none of the decoders' raw lines on the terminal
    data = (tmp_path / "L.png").read_bytes()
    (tmp_path / "trunc.png").write_bytes(data[:len(data) // 2])
    (tmp_path / "garbage.png").write_bytes(data[:8] + bytes(range(256)) * 8)
    for name, says in (("trunc.png", "the decoder says: Read Error"), ("garbage.png", "damaged, truncated or not")):
        bad = base.copy()
        bad[bad.index(str(tmp_path / "L.png"))] = str(tmp_path / name)
        assert main(bad + ["--out", str(tmp_path / "s.ply")]) == 2
        err = capfd.readouterr().err
        assert "cannot be read as an image" in err and says in err, err
        assert "libpng" not in err and "[ERROR" not in err and "grfmt" not in err
        assert err.count("\n") == 1
