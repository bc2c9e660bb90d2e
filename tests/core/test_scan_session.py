"""Scan session format v1 (core/io/scan_session.py): round trip, report against analytic and
simulator truth, catalog entry, missing / damaged parts, re-analysis, import."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from core.errors import CompatibilityError, InputError
from core.io.catalog import Catalog
from core.io.heightmap_files import write_heightmap
from core.io.scan_session import (FORMAT, analyse_heightmap, import_heightmap_file, is_scan_session, new_scan_folder,
                                  open_scan_session, save_report, summary_text, write_scan_session)
from core.sim.specimens import comparison_specimen
from core.surface.heightmap import HeightMap
from core.surface.params import height_parameters

A_MM = 0.010          # sine amplitude
WAVELENGTH_MM = 0.2   # << 0.8 mm cut-off: the datum removes none of it (transmission 1 - 1.5e-5)


def sine_map(phase: float = 0.3) -> HeightMap:
    """z = A sin(2 pi x / lambda), 40 samples per period, 5 x 3 mm."""
    dx, dy = 0.005, 0.02
    x = np.arange(1000) * dx
    z = np.tile(A_MM * np.sin(2 * np.pi * x / WAVELENGTH_MM + phase), (150, 1))
    return HeightMap(z, dx, dy, x0_mm=-2.5, y0_mm=10.0)


@pytest.fixture(scope="module")
def sine_report():
    return analyse_heightmap(sine_map())


def test_sine_report_matches_analytic_values(sine_report):
    f = sine_report["figures"]
    assert f["Sa_um"] == pytest.approx(2 * A_MM / math.pi * 1e3, rel=0.01)       # Sa = 2A/pi
    assert f["Sq_um"] == pytest.approx(A_MM / math.sqrt(2) * 1e3, rel=0.01)      # Sq = A/sqrt 2
    assert f["Sku"] == pytest.approx(1.5, abs=0.02) and abs(f["Ssk"]) < 0.02
    assert f["Sz_um"] == pytest.approx(2 * A_MM * 1e3, rel=0.01)
    assert sine_report["cutoff_mm"] == 0.8 and sine_report["length_mm"] == pytest.approx(149 * 0.02)
    # the default grading is calibrated at 0.05 mm: a 0.005 mm map must not be graded, and says why
    assert sine_report["grade"] is None and "0.05 mm" in sine_report["grading"]["note"]
    assert sine_report["maps"]["s_best_px"].shape == (150, 1000)
    json.dumps({k: v for k, v in sine_report.items() if k != "maps"}, allow_nan=False)  # strict JSON


def test_round_trip_with_points_flags_intensity_and_catalog(tmp_path, sine_report, rng):
    hm = sine_map()
    pts = hm.points()
    repaired = rng.random(len(pts)) < 0.1
    intensity = rng.uniform(0, 255, len(pts))
    mask = np.zeros(hm.shape, bool)
    mask[10:20, 100:200] = True
    cat = Catalog(tmp_path / "catalog.sqlite")
    folder = tmp_path / "scans" / "s1"
    s = write_scan_session(folder, hm, points=pts, repaired=repaired, report=sine_report, source="sim:cell",
                           calibrations={"camera": tmp_path / "camera.json", "light_plane": tmp_path / "plane.json"},
                           frame="sensor", intensity=intensity, repaired_mask=mask, catalog=cat)
    assert is_scan_session(folder)
    assert not list(folder.glob(".*.tmp"))                                # atomic writes leave no temp files
    o = open_scan_session(folder)
    assert o.complete, o.problems
    np.testing.assert_array_equal(o.heightmap.z_mm, hm.z_mm)
    assert (o.heightmap.dx_mm, o.heightmap.dy_mm, o.heightmap.x0_mm, o.heightmap.y0_mm) == (0.005, 0.02, -2.5, 10.0)
    np.testing.assert_array_equal(o.points, pts)
    np.testing.assert_array_equal(o.repaired, repaired)
    np.testing.assert_allclose(o.intensity, intensity, rtol=1e-6)          # stored as float32
    np.testing.assert_array_equal(o.repaired_mask, mask)
    assert o.report["figures"] == s.report["figures"] and len(o.report["segments"]) == len(sine_report["segments"])
    np.testing.assert_allclose(o.s_best, sine_report["maps"]["s_best_px"], equal_nan=True)
    m = o.manifest
    assert m["format"] == FORMAT and m["schema_version"] == 1 and m["units"] == "mm" and m["frame"] == "sensor"
    assert m["source"] == "sim:cell" and m["calibrations"]["camera"].endswith("camera.json")
    assert m["counts"]["points"] == len(pts) and m["counts"]["repaired_points"] == int(repaired.sum())
    assert m["counts"]["heightmap_rows"] == 150 and m["counts"]["repaired_cells"] == 10 * 100
    # the catalog entry: kind scan, one-line summary
    e = cat.get(folder)
    assert e.kind == "scan" and e.summary["text"] == o.summary == summary_text(sine_report)
    assert e.summary["text"].startswith("Sa 6.") and "not graded" in e.summary["text"] and e.summary["text"].endswith("3 mm")
    # the point cloud is a plain PLY others read too
    from core.io.pointcloud import read_ply

    d = read_ply(folder / "points.ply")
    np.testing.assert_array_equal(d["points"], pts)
    np.testing.assert_array_equal(d["repaired"] > 0, repaired)


def test_heightmap_only_session_and_rewrite_removes_old_parts(tmp_path, sine_report):
    hm = sine_map()
    folder = tmp_path / "s"
    write_scan_session(folder, hm, points=hm.points(), report=sine_report)
    s = write_scan_session(folder, hm)                                     # same folder, no points, no report
    o = open_scan_session(folder)
    assert o.complete and o.points is None and o.report is None and not (folder / "points.ply").exists()
    assert s.summary == "not analysed, 3 mm" and o.can_show() == ["3-D view", "height map", "export", "re-analysis"]


def test_specimens_graded_by_their_label_and_sa_matches_simulator_truth():
    for name, label in (("Ra6.3", "smooth"), ("Ra800", "very rough")):
        sim = comparison_specimen(name, size_mm=(10.0, 20.0), spacing_mm=0.05, seed=7)
        assert sim.heightmap.meta["label"] == label
        rep = analyse_heightmap(sim.heightmap)
        my, mx = rep["settings"]["margin_px"]
        truth_sa_um = height_parameters(sim.truth.roughness_mm[my:-my, mx:-mx])[0] * 1e3   # FFT truth, same area
        assert rep["figures"]["Sa_um"] == pytest.approx(truth_sa_um, rel=0.02)
        assert rep["grade"] == label and rep["grade_basis"].startswith("roughest of 4 segments")
        assert all(s["grade"] == label for s in rep["segments"])


def _full_session(tmp_path, sine_report):
    hm = sine_map()
    pts = hm.points()[::7]
    folder = tmp_path / "full"
    write_scan_session(folder, hm, points=pts, repaired=np.zeros(len(pts), bool), report=sine_report, source="t")
    return folder


def test_missing_and_damaged_parts_are_named_with_what_can_still_be_shown(tmp_path, sine_report):
    folder = _full_session(tmp_path, sine_report)
    (folder / "points.ply").unlink()
    s = open_scan_session(folder)
    assert s.points is None and s.heightmap is not None and s.report is not None
    assert "points.ply (the point cloud) is missing" in s.problem_text() and "Still shown: 3-D view, height map" in s.problem_text()
    with pytest.raises(InputError, match="points.ply"):
        open_scan_session(folder, strict=True)

    folder = _full_session(tmp_path / "b", sine_report)
    raw = (folder / "points.ply").read_bytes()
    (folder / "points.ply").write_bytes(raw[: len(raw) // 2])
    s = open_scan_session(folder)
    assert s.points is None and "truncated" in s.problem_text() and "3-D view" in s.can_show()

    folder = _full_session(tmp_path / "c", sine_report)
    (folder / "report.json").write_text('{"schema_version": 1, "kind": "weldscope.scan-rep', encoding="utf-8")
    s = open_scan_session(folder)
    assert s.report is None and "report.json is damaged" in s.problem_text() and "re-analyse" in s.problem_text()
    assert "report" not in s.can_show() and "re-analysis" in s.can_show()

    folder = _full_session(tmp_path / "d", sine_report)
    (folder / "heightmap.npy").write_bytes(b"not an array")
    s = open_scan_session(folder)
    assert s.heightmap is None and "height map cannot be read" in s.problem_text()
    assert s.can_show() == ["3-D view", "report", "segment plot"]

    folder = _full_session(tmp_path / "e", sine_report)
    (folder / "heightmap.json").unlink()
    s = open_scan_session(folder)                                          # spacing recovered from the manifest
    assert s.heightmap is not None and s.heightmap.dx_mm == 0.005 and "spacing was taken from manifest.json" in s.problem_text()

    folder = _full_session(tmp_path / "g", sine_report)
    m = json.loads((folder / "manifest.json").read_text())
    del m["files"]                                                         # a hand-edited manifest
    (folder / "manifest.json").write_text(json.dumps(m))
    s = open_scan_session(folder)
    assert s.complete and s.points is not None and s.report is not None

    folder = _full_session(tmp_path / "f", sine_report)
    (folder / "manifest.json").unlink()
    s = open_scan_session(folder)
    assert "manifest.json is missing" in s.problem_text() and s.heightmap is not None and s.points is not None

    for name in ("heightmap.npy", "points.ply", "report.json"):
        (folder / name).write_bytes(b"\x00garbage")
    with pytest.raises(InputError, match="Nothing of the scan session"):
        open_scan_session(folder)


def test_not_a_scan_session_and_newer_versions(tmp_path, sine_report):
    with pytest.raises(InputError, match="does not exist"):
        open_scan_session(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="not a Weldscope scan session"):
        open_scan_session(tmp_path / "empty")
    rec = tmp_path / "rec"
    rec.mkdir()
    (rec / "manifest.json").write_text(json.dumps({"format": "weldscope-recording", "schema_version": 1}))
    with pytest.raises(InputError, match="recording"):
        open_scan_session(rec)
    with pytest.raises(InputError, match="recording"):
        write_scan_session(rec, sine_map())                                # never overwrite another session kind
    folder = _full_session(tmp_path, sine_report)
    m = json.loads((folder / "manifest.json").read_text())
    m["schema_version"] = 2
    (folder / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(CompatibilityError, match="newer Weldscope"):
        open_scan_session(folder)


def test_write_refuses_inconsistent_input(tmp_path):
    hm = sine_map()
    with pytest.raises(InputError, match="frame"):
        write_scan_session(tmp_path / "a", hm, frame="camera-ish")
    with pytest.raises(InputError, match="intensity has 3 values"):
        write_scan_session(tmp_path / "a", hm, points=hm.points()[:10], intensity=np.ones(3))
    with pytest.raises(InputError, match="repaired_mask"):
        write_scan_session(tmp_path / "a", hm, repaired_mask=np.zeros((3, 3), bool))
    assert not (tmp_path / "a").exists()                                   # nothing written on refusal


def test_analysis_error_is_stored_and_scan_still_written(tmp_path):
    small = HeightMap(np.zeros((20, 20)), 0.05, 0.05)                      # 1 x 1 mm: nothing left after cropping
    s = write_scan_session(tmp_path / "small", small, analyse=True)
    assert s.report is None and "leaves nothing to evaluate" in s.manifest["analysis_error"]
    o = open_scan_session(tmp_path / "small")
    assert "not analysed" in o.problem_text() and o.heightmap is not None


def test_save_report_after_reanalysis_updates_manifest_and_catalog(tmp_path):
    sim = comparison_specimen("Ra100", size_mm=(10.0, 20.0), spacing_mm=0.05, seed=7)
    cat = Catalog(tmp_path / "catalog.sqlite")
    folder = tmp_path / "spec"
    s = write_scan_session(folder, sim.heightmap, analyse=True, catalog=cat)
    assert s.report["grade"] == "rough" and "graded rough" in cat.get(folder).summary["text"]
    rep = analyse_heightmap(s.heightmap, cutoff_mm=2.5)
    o = save_report(folder, rep, catalog=cat)
    o2 = open_scan_session(folder)
    assert o2.complete and o2.report["cutoff_mm"] == 2.5 and o2.report["grade"] is None
    assert "2.5 mm cut-off" in o2.report["grading"]["note"]                # grades need the grading's 0.8 mm
    assert o2.manifest["summary"] == o.summary == cat.get(folder).summary["text"] and "not graded" in o.summary
    # a longer cut-off leaves more of the form in the roughness: Sa grows
    assert o2.report["figures"]["Sa_um"] > s.report["figures"]["Sa_um"]


def test_import_heightmap_file(tmp_path):
    sim = comparison_specimen("Ra800", size_mm=(10.0, 20.0), spacing_mm=0.05, seed=7)
    write_heightmap(tmp_path / "spec.x3p", sim.heightmap)
    cat = Catalog(tmp_path / "catalog.sqlite")
    folder = new_scan_folder(tmp_path, "spec")
    assert folder.parent == tmp_path / "scans" and folder.name.endswith("_spec")
    s = import_heightmap_file(tmp_path / "spec.x3p", folder, catalog=cat)
    assert s.report["grade"] == "very rough" and s.source.startswith("import:") and s.manifest["frame"] == "unknown"
    np.testing.assert_allclose(open_scan_session(folder).heightmap.z_mm, sim.heightmap.z_mm, atol=1e-12)
    assert cat.get(folder).kind == "scan"
    with pytest.raises(InputError, match="not empty"):
        import_heightmap_file(tmp_path / "spec.x3p", folder)
    np.save(tmp_path / "bare.npy", sim.heightmap.z_mm)
    with pytest.raises(InputError, match="spacing"):
        import_heightmap_file(tmp_path / "bare.npy", tmp_path / "bare_scan")


def test_stored_scan_on_the_cell_grid_is_graded_with_the_matching_table():
    """A scan saved from the default cell (x 0.05 mm, y 0.12 mm between profiles) picks the table
    calibrated for that grid, and a specimen of known grade gets that grade; a grid without a table
    says why instead of grading."""
    from bench.roughness import sampled_specimen
    from core.sim.specimens import COMPARISON_GRADES

    g = COMPARISON_GRADES[-1]
    hm = sampled_specimen(g.name, seed=9, spacing_mm=0.05, spacing_y_mm=0.12, size_mm=(10.0, 16.0))
    rep = analyse_heightmap(hm, x_range_mm=None)
    assert rep["grading"]["file"].endswith("grading_0.05x0.12mm.json")
    assert rep["grade"] == g.label, rep["grading"]
    odd = sampled_specimen(g.name, seed=9, spacing_mm=0.05, spacing_y_mm=0.09, size_mm=(10.0, 16.0))
    rep2 = analyse_heightmap(odd, x_range_mm=None)
    assert rep2["grade"] is None
    assert "no grading table was calibrated" in rep2["grading"]["note"]
