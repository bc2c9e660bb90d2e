"""Review workspace, scan sessions: listed beside recordings, opened without blocking, figures,
3-D view with repaired points, height map, segment plot, colour toggle, re-analysis, export,
import, and a damaged session shown as far as it can be."""
from __future__ import annotations

import numpy as np
import pytest

from app.context import AppContext
from app.review.workspace import ReviewWorkspace
from app.workers import stop_all_tasks
from core.frame import Frame
from core.io.catalog import open_catalog
from core.io.heightmap_files import read_heightmap, write_heightmap
from core.io.recording import RecordingWriter
from core.io.scan_session import open_scan_session, write_scan_session
from core.sim.specimens import bead_map, comparison_specimen
from widgets.scan_report import _fmt


@pytest.fixture
def ctx(tmp_path, monkeypatch):
    monkeypatch.setenv("WELDSCOPE_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.setenv("WELDSCOPE_DATA_DIR", str(tmp_path / "data"))
    c = AppContext()
    yield c
    assert stop_all_tasks()


def _bead_session(folder, catalog=None):
    """A 30 mm bead (smooth then rough) whose points carry repaired flags on a known patch."""
    hm = bead_map(length_mm=30.0, width_mm=12.0, spacing_mm=0.05,
                  grades=((0.0, "smooth"), (15.0, "rough")), seed=4).heightmap
    mask = np.zeros(hm.shape, bool)
    mask[100:140, 90:130] = True                                      # 40 x 40 repaired cells
    X, Y = np.meshgrid(hm.x_mm, hm.y_mm)
    pts = np.column_stack([X.ravel(), Y.ravel(), hm.z_mm.ravel()])
    return write_scan_session(folder, hm, points=pts, repaired=mask.ravel(), repaired_mask=mask, source="sim:cell",
                              frame="sensor", analyse=True, catalog=catalog)


def _wait_loaded(qtbot, ws):
    qtbot.waitUntil(lambda: ws.scan_view is not None and ws.scan_view.data is not None and not ws.scan_view._busy,
                    timeout=20000)


def test_scan_sessions_listed_opened_and_shown(qtbot, ctx, tmp_path):
    data = ctx.data_dir
    w = RecordingWriter(data / "recordings" / "rec", "sim:cell", {})
    w.append(Frame(0, 0.0, np.zeros((16, 16), np.uint8)))
    w.close()
    s = _bead_session(data / "scans" / "bead")                              # on disk, not indexed
    other = _bead_session(tmp_path / "elsewhere" / "bead2", catalog=open_catalog(data))  # indexed, stored elsewhere
    ws = ReviewWorkspace(ctx)
    qtbot.addWidget(ws)
    ws.resize(1500, 950)
    ws.show()
    with qtbot.waitSignal(ws.sessions_loaded, timeout=10000):
        pass
    kinds = {r.name: (r.kind, r.status, r.summary_text) for r in ws.rows}
    assert kinds["rec"][0] == "recording"
    assert kinds["bead"] == ("scan", "on disk", s.summary) and kinds["bead2"][:2] == ("scan", "indexed")
    assert s.summary.startswith("Sa ") and s.summary.endswith("30 mm")
    assert ws.select_path(str(s.folder))
    _wait_loaded(qtbot, ws)
    v = ws.scan_view
    assert ws.detail_stack.currentWidget() is v and not ws.replay_button.isEnabled()
    rep = s.report
    # the report panel shows the stored figures and grade
    assert v.report.value_text("Sa_um") == _fmt(rep["figures"]["Sa_um"], "height")
    assert v.report.value_text("dtc") == f"{rep['figures']['dtc']:.0f}"
    assert v.report.grade_text() == rep["grade"].upper()
    # segment plot: one entry per segment, Sa as in the report
    assert len(v.plot.segments) == len(rep["segments"]) >= 5
    np.testing.assert_allclose(v.plot.values("sa"), [g["Sa_um"] for g in rep["segments"]])
    # 3-D view: scan points coloured by height, the repaired patch in red
    assert {"scan", "repaired"} <= set(v.scene.names())
    assert int(v.data.repaired.sum()) == 40 * 40 and v.data.points_from == "point cloud"
    assert v.data.coarseness is not None and np.isfinite(v.data.coarseness).any()
    # height map image: the weld runs left to right (transposed), repaired cells red
    assert v.map_view.image_size() == (s.heightmap.shape[0], s.heightmap.shape[1])
    assert tuple(v.data.image_bgr[110, 120]) == (48, 48, 255)
    qtbot.wait(300)
    ws.grab().save("/tmp/review_scan_height.png")
    v.set_colour_mode("coarseness")
    assert "scan_pending" in v.scene.names() and "S_best" in v.legend.text()
    qtbot.wait(300)
    ws.grab().save("/tmp/review_scan_coarseness.png")

    # re-analyse at another cut-off: runs in a worker, is saved in the session, changes the figures
    with qtbot.waitSignal(v.reanalysed, timeout=20000):
        v.reanalyse(2.5)
    stored = open_scan_session(s.folder).report
    assert stored["cutoff_mm"] == 2.5 and v.data.report["cutoff_mm"] == 2.5 and stored["grade"] is None
    assert v.report.grade_text() == "NOT GRADED" and v.report.note_label.text().startswith("Not graded")
    assert v.report.value_text("Sa_um") == _fmt(stored["figures"]["Sa_um"], "height") != _fmt(rep["figures"]["Sa_um"], "height")

    # export: X3P and CSV read back to the same heights
    for suffix in (".x3p", ".csv"):
        out = tmp_path / f"export{suffix}"
        with qtbot.waitSignal(v.exported, timeout=10000):
            v.export_to(str(out))
        back = read_heightmap(out)
        np.testing.assert_allclose(back.z_mm, s.heightmap.z_mm, atol=1e-9)
        assert back.dx_mm == pytest.approx(0.05)

    # back to the recording: the recording panel again
    assert ws.select_path(str((data / "recordings" / "rec").resolve()))
    qtbot.waitUntil(lambda: ws.details is not None, timeout=5000)
    assert ws.detail_stack.currentWidget() is ws.recording_panel and ws.replay_button.isEnabled()


def test_import_height_map_from_the_gui(qtbot, ctx, tmp_path):
    sim = comparison_specimen("Ra25", size_mm=(10.0, 20.0), spacing_mm=0.05, seed=7)
    assert sim.heightmap.meta["label"] == "smooth"
    write_heightmap(tmp_path / "spec.npy", sim.heightmap)
    ws = ReviewWorkspace(ctx)
    qtbot.addWidget(ws)
    ws.resize(1500, 950)
    ws.show()
    with qtbot.waitSignal(ws.sessions_loaded, timeout=10000):
        pass
    assert ws.rows == []
    with qtbot.waitSignal(ws.scan_imported, timeout=20000) as sig:
        ws.import_heightmap(tmp_path / "spec.npy")
    folder = sig.args[0]
    assert folder.startswith(str(ctx.data_dir / "scans"))
    _wait_loaded(qtbot, ws)
    assert ws.selected_path() == folder and ws.scan_view.report.grade_text() == "SMOOTH"
    assert open_catalog(ctx.data_dir).get(folder).kind == "scan"
    # a flat specimen (tens of um on 10 x 20 mm) gets a height exaggeration in 3-D
    assert ws.scan_view.z_scale > 1 and ws.scan_view.data.points_from == "height map"
    qtbot.wait(300)
    ws.grab().save("/tmp/review_scan_import.png")


def test_damaged_scan_shows_what_it_can(qtbot, ctx):
    s = _bead_session(ctx.data_dir / "scans" / "damaged")
    (s.folder / "points.ply").write_bytes((s.folder / "points.ply").read_bytes()[:5000])
    (s.folder / "report.json").write_text("{broken", encoding="utf-8")
    ws = ReviewWorkspace(ctx)
    qtbot.addWidget(ws)
    ws.show()
    with qtbot.waitSignal(ws.sessions_loaded, timeout=10000):
        pass
    assert ws.select_path(str(s.folder))
    _wait_loaded(qtbot, ws)
    v = ws.scan_view
    text = v.problems_label.text()
    assert v.problems_label.isVisible() and "points.ply is damaged" in text and "truncated" in text
    assert "report was missing or unreadable" in text
    # the report was rebuilt from the height map (and saved), the 3-D view uses the height map's grid
    assert "analysed now" in text and v.data.points_from == "height map" and v.report.report is not None
    assert open_scan_session(s.folder).report is not None
