"""Segment figures along the weld (batch = live), low delay, grading file and calibration."""
from __future__ import annotations

import json

import numpy as np
import pytest

from core.errors import CalibrationError, CompatibilityError, InputError
from core.sim.specimens import bead_map
from core.surface.grading import calibrate
from core.surface.grading_file import DEFAULT_PATH, load_grading, save_grading, to_dict
from core.surface.segments import SegmentAnalyzer, segment_figures


@pytest.fixture(scope="module")
def bead():
    return bead_map(length_mm=45.0, grades=((0.0, "smooth"), (15.0, "rough"), (30.0, "very rough")),
                    ripple_mm=0.0, seed=3)


def test_live_equals_batch_and_low_delay(bead):
    hm = bead.heightmap
    batch = segment_figures(hm, x_range_mm="auto")
    an = SegmentAnalyzer(hm.x_mm, hm.dy_mm, 5.0, x_range_mm="auto", y0_mm=hm.y0_mm)
    first_at = None
    live = []
    for i, row in enumerate(hm.z_mm):
        new = an.add_rows(row)
        if new and first_at is None:
            first_at = i + 1
        live += new
    live += an.finish()
    assert [f.Sa_um for f in live] == pytest.approx([f.Sa_um for f in batch])
    assert [f.dtc for f in live] == pytest.approx([f.dtc for f in batch])
    # the first segment is reported 0.75 lambda_c (the datum's look-ahead) after its end
    assert first_at == an.seg_rows + an.m
    assert an.m * hm.dy_mm == pytest.approx(0.6, abs=hm.dy_mm)


def test_segments_follow_the_true_grades(bead):
    table = load_grading()
    figs = segment_figures(bead.heightmap, x_range_mm="auto", grading=table)
    starts = [0.0, 15.0, 30.0]
    names = ["smooth", "rough", "very rough"]
    checked = 0
    for f in figs:
        inside = [n for s, n, e in zip(starts, names, starts[1:] + [1e9]) if f.y0_mm >= s + 0.6 and f.y1_mm <= e - 0.6]
        if inside:
            assert f.grade == inside[0], (f.y0_mm, f.y1_mm, f.dtc)
            checked += 1
    assert checked >= 5


def test_segments_with_missing_points(bead):
    hm = bead.heightmap
    z = hm.z_mm.copy()
    z[100:110, 150:200] = np.nan
    from core.surface.heightmap import HeightMap

    figs = segment_figures(HeightMap(z, hm.dx_mm, hm.dy_mm), x_range_mm="auto")
    assert all(np.isfinite(f.dtc) for f in figs)
    assert figs[0].valid_fraction == 1.0 and figs[1].valid_fraction < 1.0   # rows 100-109 are in segment 2


def test_default_grading_file_loads():
    t = load_grading()
    assert t.labels == ["smooth", "rough", "very rough"]
    thr = t.primary.thresholds
    assert thr[0] < thr[1]
    assert t.spacing_mm == 0.05 and t.cutoff_mm == 0.8
    d = json.loads(DEFAULT_PATH.read_text())
    assert d["schema_version"] == 1 and d["kind"] == "weldscope.grading"


def test_calibration_thresholds_and_roundtrip(tmp_path):
    t = calibrate({"smooth": [100, 110], "rough": [200, 210], "very rough": [400, 500]},
                  {"smooth": [5, 9], "rough": [8, 20], "very rough": [50, 80]})
    assert t.primary.thresholds[0] == pytest.approx(np.sqrt(110 * 200))
    assert t.others[0].thresholds[0] is None          # the Sa references overlap
    assert t.grade(120) == "smooth" and t.grade(250) == "rough" and t.grade(1e4) == "very rough"
    assert t.grade(float("nan")) is None
    p = save_grading(tmp_path / "g.json", t)
    t2 = load_grading(p)
    assert to_dict(t2) == to_dict(t)


def test_overlapping_references_refused():
    with pytest.raises(CalibrationError, match="overlap"):
        calibrate({"smooth": [100, 250], "rough": [200, 300], "very rough": [400, 500]})


def test_grading_file_errors(tmp_path):
    p = tmp_path / "g.json"
    p.write_text('{"kind": "something"}')
    with pytest.raises(InputError, match="not a Weldscope grading file"):
        load_grading(p)
    d = to_dict(load_grading())
    d["schema_version"] = 99
    p.write_text(json.dumps(d))
    with pytest.raises(InputError, match="schema_version 99"):
        load_grading(p)


def test_grading_compatibility():
    t = load_grading()
    t.check_compatible(0.05, 0.8, 5)
    with pytest.raises(CompatibilityError, match="spacing"):
        t.check_compatible(0.02, 0.8)
    with pytest.raises(CompatibilityError, match="cut-off"):
        t.check_compatible(0.05, 2.5)


def test_default_grading_file_is_what_calibration_gives():
    """resources/grading_default.json is reproducible: calibrating on the same reference specimens
    (bench roughness --write-grading) gives the same thresholds."""
    from bench.roughness import calibrate_default

    t = calibrate_default()
    stored = load_grading()
    assert t.primary.thresholds == pytest.approx(stored.primary.thresholds, rel=1e-9)
    assert t.labels == stored.labels
