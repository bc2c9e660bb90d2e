"""The whole pair -> PoolResult on simulated pairs against the simulator's truth (the issue's
bars: tracer heights <= 0.05 mm and <= 4 %, inlier rate >= 12 %), the technician's error cases,
and the ``weldscope pool`` command line."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from core.errors import CompatibilityError, InputError
from core.sim.stereo_rig import default_rig
from core.sim.weld_pool import WeldPoolScene, ideal_preset_calibration
from core.stereo.pipeline import NoSurfaceError, PoolConfig, PoolReconstructor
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
        assert list(s) == ["matches", "inliers", "inlier_rate", "points", "depth_mm", "width_mm", "length_mm", "seconds"]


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
    assert list(out) == ["matches", "inliers", "inlier_rate", "points", "depth_mm", "width_mm", "length_mm", "seconds"]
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
