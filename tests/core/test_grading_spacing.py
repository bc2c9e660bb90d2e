"""Grading tables per sampling grid: the table for the default cell's 0.05 x 0.12 mm live grid
grades simulated specimens and weld beads of known grade correctly (the simulator's labels, not
what the code printed before), a table is never applied to a grid it was not calibrated on, and a
pass without a table is told why and what to do."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bench.roughness import calibrate_default, sampled_specimen
from core.errors import CompatibilityError
from core.sim.specimens import COMPARISON_GRADES, bead_map
from core.surface.grading import select_table, table_for_profiles
from core.surface.grading_file import DEFAULT_PATH, load_grading, load_gradings, save_grading, to_dict
from core.surface.heightmap import HeightMap
from core.surface.segments import SegmentAnalyzer, segment_figures

CELL_GRID = (0.05, 0.12)     # x resampled from the sensor's ~0.031 mm columns; y = 6 mm/s / 50 fps


@pytest.fixture(scope="module")
def tables():
    t, problems = load_gradings()
    assert problems == []
    return t


def test_shipped_tables(tables):
    grids = [(t.spacing_mm, t.spacing_y_mm) for t in tables]
    assert grids[0] == (0.05, 0.05) and tables[0].source == str(DEFAULT_PATH)    # the default first
    assert CELL_GRID in grids
    cell = select_table(tables, *CELL_GRID)
    assert not cell.square and cell.cutoff_mm == 0.8 and cell.dtc_lmax == 5 and cell.segment_mm == 5.0
    assert cell.labels == tables[0].labels
    assert "point-sampled" in cell.references["sampling"]


def test_comparison_specimens_get_their_grade_at_the_cell_grid(tables):
    """Specimens of other seeds than the calibration's (101-103), scanned on the cell's grid: every
    segment gets the grade the specimen stands for."""
    table = select_table(tables, *CELL_GRID)
    default = tables[0]
    n = 0
    for g in COMPARISON_GRADES:
        hm = sampled_specimen(g.name, seed=7, spacing_mm=CELL_GRID[0], spacing_y_mm=CELL_GRID[1], size_mm=(10.0, 22.0))
        assert (hm.dx_mm, hm.dy_mm) == CELL_GRID
        figs = segment_figures(hm, grading=table)
        assert len(figs) >= 3
        assert [f.grade for f in figs] == [g.label] * len(figs), (g.name, [round(f.dtc) for f in figs])
        n += len(figs)
        # the default (0.05 mm square) table is not applied to this grid: figures, no grade
        assert all(f.grade is None for f in segment_figures(hm, grading=default))
    assert n >= 12


def test_weld_bead_grades_follow_the_truth_at_the_cell_grid(tables):
    """A bead whose roughness grade changes along the weld, point-sampled on the cell's grid: each
    segment well inside one stretch gets that stretch's grade (truth grade_map)."""
    table = select_table(tables, *CELL_GRID)
    b = bead_map(length_mm=40.0, width_mm=11.0, spacing_mm=0.01,
                 grades=((0.0, "smooth"), (13.0, "rough"), (27.0, "very rough")), ripple_mm=0.0, seed=5)
    hm = b.heightmap
    kx, ky = 5, 12
    sub = HeightMap(np.ascontiguousarray(hm.z_mm[::ky, ::kx]), 0.05, 0.12, hm.x0_mm, 0.0)
    rows_grade = b.truth.grade_map[::ky]
    figs = segment_figures(sub, x_range_mm="auto", grading=table)
    checked = 0
    for f in figs:
        r0, r1 = f.rows
        lo, hi = max(r0 - 8, 0), min(r1 + 8, rows_grade.size)      # + 1 mm: the cross-fade and datum context
        idx = set(rows_grade[lo:hi].tolist())
        if len(idx) == 1:
            assert f.grade == b.truth.grades[idx.pop()], (f.y0_mm, f.y1_mm, f.dtc)
            checked += 1
    assert checked >= 4


def test_table_is_only_used_on_its_grid(tables):
    default = tables[0]
    an = SegmentAnalyzer(np.arange(200) * 0.05, 0.12, grading=default)
    assert an.grading is None and "0.05 mm (x) x 0.12 mm (y)" in an.grading_note
    assert "calibrated at 0.05 mm" in an.grading_note
    an = SegmentAnalyzer(np.arange(200) * 0.05, 0.05, grading=default)
    assert an.grading is default and an.grading_note == ""
    cell = select_table(tables, *CELL_GRID)
    cell.check_compatible(0.05, 0.8, 5, spacing_y_mm=0.12)
    with pytest.raises(CompatibilityError, match="0.05 mm \\(x, across\\) x 0.12 mm"):
        cell.check_compatible(0.05, 0.8)             # a square 0.05 mm map
    with pytest.raises(CompatibilityError, match="cut-off"):
        cell.check_compatible(0.05, 2.5, spacing_y_mm=0.12)


def test_select_table_says_what_exists_and_what_to_do(tables):
    assert select_table(tables, 0.05, 0.05) is tables[0]
    assert select_table(tables, 0.0502, 0.1196).spacing_y_mm == 0.12           # encoder jitter within 2 %
    with pytest.raises(CompatibilityError) as e:
        select_table(tables, 0.12, 0.12, source="scan.x3p")
    msg = str(e.value)
    assert "scan.x3p is sampled at 0.12 mm" in msg and "0.05 mm" in msg and "--write-grading" in msg


def test_live_pass_table_choice(tables):
    """The cell: 0.12 mm pitch, sensor columns every 0.031 mm -> the 0.05 x 0.12 table."""
    t, why = table_for_profiles(tables, 0.12, 0.0312)
    assert why == "" and (t.spacing_mm, t.spacing_y_mm) == CELL_GRID
    t, why = table_for_profiles(tables, 0.05, 0.0312)                      # make_cell(speed_mm_s=2.5)
    assert why == "" and t is tables[0]
    # a sensor coarser than the table's x spacing: no upsampling
    t, why = table_for_profiles(tables, 0.12, 0.08)
    assert t is None and why.startswith("Not graded") and "invent texture" in why
    # a pitch without a table: why, and what to do
    t, why = table_for_profiles(tables, 0.2, 0.03)
    assert t is None and "0.2 mm apart" in why and "no grading table" in why
    assert "speed" in why and "0.05, 0.12 mm" in why


def test_spacing_y_roundtrip_and_old_files(tmp_path, tables):
    cell = select_table(tables, *CELL_GRID)
    p = save_grading(tmp_path / "g.json", cell)
    assert to_dict(load_grading(p)) == to_dict(cell)
    d = json.loads(DEFAULT_PATH.read_text())
    assert "spacing_y_mm" not in d["conditions"]                   # first files: square grid
    assert load_grading(DEFAULT_PATH).spacing_y_mm == 0.05


def test_damaged_table_does_not_hide_the_others(tmp_path, tables):
    save_grading(tmp_path / "grading_default.json", tables[0])
    (tmp_path / "grading_bad.json").write_text("{")
    got, problems = load_gradings(tmp_path)
    assert len(got) == 1 and len(problems) == 1 and "grading_bad.json" in problems[0]


@pytest.mark.slow
def test_cell_grid_table_is_what_calibration_gives(tables):
    """resources/grading_0.05x0.12mm.json is reproducible with
    ``python -m bench roughness --write-grading ... --spacing-mm 0.05 --spacing-y-mm 0.12``."""
    t = calibrate_default(spacing_mm=CELL_GRID[0], spacing_y_mm=CELL_GRID[1])
    stored = select_table(tables, *CELL_GRID)
    assert t.primary.thresholds == pytest.approx(stored.primary.thresholds, rel=1e-9)
    assert t.references["sampling"] == stored.references["sampling"]
