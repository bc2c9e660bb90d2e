"""Inspect > Surface on the default simulated cell (make_cell: 6 mm/s, 50 fps, 0.12 mm profile pitch):
the live pass, measured from the camera images (truth deleted), is resampled onto the grid of the
0.05 x 0.12 mm grading table and graded; the grade equals the one the same table gives the cell's
exact surface (the simulator's workpiece, the independent reference) on the same grid."""
from __future__ import annotations

import copy

import numpy as np
import pytest

import app.workers as workers
from app.context import AppContext

pytestmark = pytest.mark.gl

N_FRAMES = 50          # one 5 mm segment: 42 rows + 0.6 mm (5 rows) look-ahead, the datum crops the first 5


@pytest.fixture(scope="module")
def cell_frames():
    from core.sim.cell import make_cell

    sc = make_cell()
    frames = []
    for i in range(N_FRAMES):
        f = sc.render(i)
        f = copy.copy(f)
        f.meta = {k: v for k, v in f.meta.items() if k != "truth"}      # the page never sees the truth
        frames.append(f)
    return sc, frames


def test_default_cell_live_pass_is_graded(qtbot, show_page, env, cell_frames):
    from app.inspect.modes.surface import SurfacePage
    from core.surface.heightmap import HeightMap
    from core.surface.segments import segment_figures

    sc, frames = cell_frames
    ctx = AppContext()
    page = SurfacePage(ctx)
    show_page(page, (1300, 760))
    try:
        page.source_box.setCurrentIndex(1)
        page.method_box.setCurrentText("model")
        page.start_pass()
        for f in frames:
            ctx.frame_arrived.emit(f)
        qtbot.waitUntil(lambda: page.model is not None and page.model.n_rows == N_FRAMES and not page._busy
                        and not page._pending, timeout=60000)
        m = page.model
        assert m.grading is not None and (m.grading.spacing_mm, m.grading.spacing_y_mm) == (0.05, 0.12)
        assert m.grading_note == "" and m.dy == pytest.approx(sc.speed_mm_s / sc.nominal_fps)
        assert np.diff(m.x_mm).mean() == pytest.approx(0.05)
        page.end_live_pass("test")
        qtbot.waitUntil(lambda: not page._busy and not page._pending and len(m.segments) >= 1, timeout=60000)
        segs = [f for f in m.segments if np.isfinite(f.dtc)]
        assert segs and all(f.grade in m.grading.labels for f in segs)
        assert [s["grade"] for s in page.plot.segments] == [f.grade for f in m.segments]
        assert "not graded" not in page.status.text()
        # reference: the exact workpiece surface on the same grid, the same table
        ys = np.array([f.meta["encoder_mm"] for f in frames])
        X, Y = np.meshgrid(m.x_mm, ys)
        zt = sc.work.height(X.ravel(), Y.ravel()).reshape(X.shape)
        ref = segment_figures(HeightMap(zt, 0.05, m.dy, float(m.x_mm[0]), float(ys[0])), x_range_mm="auto",
                              grading=m.grading)
        full = segs[0]                                   # the one full 5 mm segment
        assert full.rows == ref[0].rows
        assert full.grade == ref[0].grade, (full.dtc, ref[0].dtc)
        assert full.Sa_um == pytest.approx(ref[0].Sa_um, rel=0.25)
    finally:
        page.shutdown()
        workers.stop_all_tasks()
        page.scene.close()
