"""Inspect mode "surface" under Xvfb: a simulated pass with stripe loss is repaired and graded
segment by segment; the 3-D view shows coarseness-coloured and repaired points; no thread is left."""
from __future__ import annotations

import numpy as np
import pytest

import app.inspect.modes.surface as surface_mode
import app.workers as workers
from app.context import AppContext
from app.registry import inspect_modes

pytestmark = pytest.mark.gl


def _short_pass(seed: int = 0):
    from core.sim.specimens import bead_scan

    return bead_scan(length_mm=24.0, grades=((0.0, "smooth"), (12.0, "very rough")), seed=seed)


@pytest.fixture
def page(qtbot, show_page, env, monkeypatch):
    monkeypatch.setattr(surface_mode, "_simulate_pass", _short_pass)
    monkeypatch.setattr(surface_mode, "SIM_SPEED_MM_S", 60.0)
    ctx = AppContext()
    mode = {m.key: m for m in inspect_modes()}["surface"]
    w = mode.factory(ctx)
    show_page(w, (1300, 760))
    yield w
    w.shutdown()
    workers.stop_all_tasks()
    w.scene.close()


def test_mode_is_registered():
    m = {m.key: m for m in inspect_modes()}
    assert "surface" in m and m["surface"].order == 30


def test_pass_is_repaired_and_graded(qtbot, page):
    w = page
    w.method_box.setCurrentText("model")
    w.start_pass()
    qtbot.waitUntil(lambda: len(w.plot.segments) >= 3, timeout=60000)
    first = list(w.plot.segments)
    qtbot.waitUntil(lambda: w.model is not None and not w._busy and w.scan is not None
                    and w._fed >= w.scan.z_mm.shape[0] and not w._pending, timeout=60000)
    qtbot.wait(300)
    segs = w.plot.segments
    assert len(segs) >= 4
    assert first == segs[:len(first)]                       # figures arrive segment by segment
    smooth = [s for s in segs if s["y1"] <= 11.4]
    rough = [s for s in segs if s["y0"] >= 12.6]
    assert smooth and rough
    assert all(s["grade"] == "smooth" for s in smooth)
    assert all(s["grade"] == "very rough" for s in rough)
    # repaired points exist and are flagged as such, distinct from measured ones
    from core.laser.repair import REPAIRED

    st = np.array(w.model.status_rows)
    assert (st == REPAIRED).sum() > 0
    lost = ~np.isfinite(w.scan.z_mm)
    assert np.all(st[~lost] == 0)
    w._dirty = True
    w._update_scene()
    assert {"graded", "repaired"} <= set(w.scene.names())
    w.scene.render_now()
    w.grab().save("/tmp/ws8/surface_mode.png")


def test_open_map(qtbot, page, tmp_path):
    from core.io.heightmap_files import write_heightmap
    from core.sim.specimens import bead_map

    b = bead_map(length_mm=20.0, grades=((0.0, "rough"),), ripple_mm=0.0, seed=2)
    p = tmp_path / "bead.x3p"
    write_heightmap(p, b.heightmap)
    page.open_map(str(p))
    qtbot.waitUntil(lambda: len(page.plot.segments) >= 3 and not page._busy, timeout=30000)
    assert all(s["grade"] == "rough" for s in page.plot.segments)


def test_bad_map_shows_the_error(qtbot, page, tmp_path):
    p = tmp_path / "fake.x3p"
    p.write_text("no")
    page.open_map(str(p))
    qtbot.waitUntil(lambda: "Error" in page.status.text(), timeout=10000)
    assert "not an X3P" in page.status.text()


def test_live_frames_are_scanned_and_graded(qtbot, page):
    """Frames of the active source (3-D points per frame) become rows of the analysed scan."""
    from core.frame import Frame
    from core.sim.specimens import bead_map

    b = bead_map(length_mm=14.0, width_mm=12.0, grades=((0.0, "smooth"),), ripple_mm=0.0, seed=4)
    hm = b.heightmap
    page.source_box.setCurrentIndex(1)
    page.start_pass()
    ctx = page.context
    for i, row in enumerate(hm.z_mm):
        pts = np.column_stack([hm.x_mm, np.full(hm.x_mm.size, hm.y_mm[i]), row])
        ctx.frame_arrived.emit(Frame(i, i / 100.0, np.zeros((4, 4), np.uint8), meta={"scan_points_mm": pts,
                                                                                     "encoder_mm": float(hm.y_mm[i])}))
        if i % 40 == 0:
            qtbot.wait(1)
    qtbot.waitUntil(lambda: len(page.plot.segments) >= 2 and not page._busy and not page._pending, timeout=30000)
    assert all(s["grade"] == "smooth" for s in page.plot.segments)


def test_live_pitch_too_coarse_is_said(qtbot, page):
    from core.frame import Frame

    page.source_box.setCurrentIndex(1)
    page.start_pass()
    x = np.linspace(-5, 5, 200)
    for i in range(3):
        pts = np.column_stack([x, np.full(200, 0.4 * i), np.zeros(200)])
        page.context.frame_arrived.emit(Frame(i, i / 25, np.zeros((4, 4), np.uint8),
                                              meta={"scan_points_mm": pts, "encoder_mm": 0.4 * i}))
    assert "0.40 mm apart" in page.status.text()
    qtbot.wait(300)
    assert not page._busy and "Error" not in page.status.text() and page.model.n_rows == 3


def test_live_pitch_without_a_table_says_why_not_graded(qtbot, page):
    """Profiles 0.1 mm apart: fine enough for the cut-off, but no grading table was calibrated for
    that pitch - the segments get figures, no grade, and the page says why and what to do."""
    from core.frame import Frame
    from core.sim.specimens import bead_map

    b = bead_map(length_mm=8.0, width_mm=12.0, grades=((0.0, "smooth"),), ripple_mm=0.0, seed=4)
    hm = b.heightmap
    page.source_box.setCurrentIndex(1)
    page.start_pass()
    for i, r in enumerate(range(0, hm.z_mm.shape[0], 2)):              # every 2nd row: 0.1 mm pitch
        y = float(hm.y_mm[r])
        pts = np.column_stack([hm.x_mm, np.full(hm.x_mm.size, y), hm.z_mm[r]])
        page.context.frame_arrived.emit(Frame(i, i / 100.0, np.zeros((4, 4), np.uint8),
                                              meta={"scan_points_mm": pts, "encoder_mm": y}))
    qtbot.waitUntil(lambda: len(page.plot.segments) >= 1 and not page._busy and not page._pending, timeout=30000)
    assert page.model.grading is None and page.model.dy == pytest.approx(0.1)
    assert all(s["grade"] is None for s in page.plot.segments)
    assert all(np.isfinite(f.dtc) for f in page.model.segments)        # analysed, just not graded
    text = page.status.text()
    assert "not graded" in text and "0.1 mm apart" in text and "no grading table" in text and "speed" in text
