"""Inspect mode "pool" under Xvfb: simulated stereo pairs arrive on ``frame_arrived``, are
reconstructed in a worker, and the page shows the pair with inliers / rejected mismatches, the
surface with the pool centre, the figures against the simulator's truth and their history; a
pair without texture clears the surface and says why; no thread outlives the test."""
from __future__ import annotations

import numpy as np
import pytest

import app.workers as workers
from app.context import AppContext
from app.registry import inspect_modes

pytestmark = pytest.mark.gl


@pytest.fixture(scope="module")
def frames():
    from core.sim.weld_pool import WeldPoolScene

    sc = WeldPoolScene(seed=3, supersample=1)
    flat = WeldPoolScene(seed=3, supersample=1, texture=False)
    return sc.render(0), sc.render(40), flat.render(0)


@pytest.fixture
def page(qtbot, show_page, tmp_path, monkeypatch):
    monkeypatch.setenv("WELDSCOPE_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.setenv("WELDSCOPE_DATA_DIR", str(tmp_path / "data"))
    ctx = AppContext()
    mode = {m.key: m for m in inspect_modes()}["pool"]
    w = mode.factory(ctx)
    show_page(w, (1500, 780))
    yield ctx, w
    w.shutdown()
    assert workers.stop_all_tasks()
    assert workers.live_tasks() == 0
    w.scene.close()


def test_mode_is_registered():
    m = {m.key: m for m in inspect_modes()}
    assert "pool" in m and m["pool"].order == 40 and m["pool"].title == "Weld pool"


def test_pairs_are_reconstructed_and_shown(qtbot, page, frames):
    ctx, w = page
    f0, f1, _ = frames
    ctx.frame_arrived.emit(f0)
    qtbot.waitUntil(lambda: bool(w.processed >= 1 or w.last_error), timeout=60000)
    assert not w.last_error, w.last_error
    res = w.result
    truth = f0.meta["truth"]
    # figures against the simulator's truth
    assert abs(res.depth_mm - truth["depth_mm"]) < 0.1
    assert abs(res.width_mm - truth["width_mm"]) < 0.1 * truth["width_mm"]
    assert abs(res.length_mm - truth["length_mm"]) < 0.1 * truth["length_mm"]
    assert w.figures.value_text("Depth", "Pool") not in (None, "\u2014")
    assert float(w.figures.value_text("Inliers", "Matching")) == res.inliers
    # overlays: inlier lines (green), rejected (red) and the pool edge are all drawn
    colours = {getattr(o, "color", None) for o in w.image_view.overlays()}
    assert {"#a033e07a", "#ff3b3b", "#ffd23f"} <= colours
    assert w.image_view.image_size() == (2 * f0.image.shape[1], f0.image.shape[0])
    # 3-D: measured surface, points and the pool centre
    assert {"surface", "points", "centre"} <= set(w.scene.names())
    assert np.allclose(res.surface.centre_mm[:2], truth["centre_mm"][:2], atol=1.0)
    # history over the weld
    ctx.frame_arrived.emit(f1)
    qtbot.waitUntil(lambda: bool(w.processed >= 2 or w.last_error), timeout=60000)
    assert len(w.history) == 2 and w.history[1][0] > w.history[0][0]
    x, _ = w.depth_curve.getData()
    assert len(x) == 2
    w.scene.render_now()
    qtbot.wait(100)
    w.grab().save("/tmp/pool_mode.png")


def test_pair_without_texture_clears_the_surface(qtbot, page, frames):
    ctx, w = page
    f0, _, flat = frames
    ctx.frame_arrived.emit(f0)
    qtbot.waitUntil(lambda: bool(w.processed >= 1 or w.last_error), timeout=60000)
    assert "surface" in w.scene.names()
    ctx.frame_arrived.emit(flat)
    qtbot.waitUntil(lambda: bool(w.last_error), timeout=60000)
    assert "No surface was reconstructed" in w.last_error
    assert "No surface was reconstructed" in w.status.text()
    assert "surface" not in w.scene.names() and "centre" not in w.scene.names()
    assert "centre_label-labels" not in w.scene.plotter.actors
    assert w.figures.value_text("Depth", "Pool") == "\u2014"


def test_without_calibration_non_sim_frames_are_refused(qtbot, page, frames):
    ctx, w = page
    f0, _, _ = frames
    from core.frame import Frame

    ctx.frame_arrived.emit(Frame(0, 0.0, f0.image, f0.right, {"source": "camera"}))
    qtbot.waitUntil(lambda: bool(w.last_error), timeout=30000)
    assert "No preset stereo calibration is set" in w.last_error


def _ndc(w, xyz):
    """Normalised device coordinates (-1..1 inside the view) of shown points in the 3-D view."""
    p = w.scene.plotter
    ww, hh = p.window_size
    M = p.camera.GetCompositeProjectionTransformMatrix(ww / hh, -1, 1)
    A = np.array([[M.GetElement(i, j) for j in range(4)] for i in range(4)])
    h = np.column_stack([xyz, np.ones(len(xyz))]) @ A.T
    return h[:, :2] / h[:, 3:4]


def test_view_fits_the_surface_and_the_centre_is_marked_above_it(qtbot, page, frames):
    from app.inspect.modes.pool import Z_EXAGGERATION

    ctx, w = page
    f0, f1, _ = frames
    ctx.frame_arrived.emit(f0)
    qtbot.waitUntil(lambda: bool(w.processed >= 1 or w.last_error), timeout=60000)
    assert not w.last_error, w.last_error
    w.scene.render_now()
    S = w.result.surface
    verts, _ = S.mesh()
    shown = verts * [1.0, 1.0, Z_EXAGGERATION]
    # the whole surface is inside the view (it was cut off at the right edge), and fills it
    n = _ndc(w, shown)
    assert np.all(np.abs(n) <= 1.0), np.abs(n).max(axis=0)
    assert np.ptp(n[:, 0]) > 1.0
    # the centre marker sits above the surface (not hidden in the bowl), over the true centre,
    # with a label and a stem down to the surface
    actors = w.scene.plotter.actors
    assert {"centre", "centre_stem", "centre_label-labels"} <= set(actors)
    b = actors["centre"].GetBounds()
    assert b[4] > np.nanmax(shown[:, 2])
    truth = f0.meta["truth"]["centre_mm"]
    assert abs((b[0] + b[1]) / 2 - truth[0]) < 1.0 and abs((b[2] + b[3]) / 2 - truth[1]) < 1.0
    assert np.all(np.abs(_ndc(w, np.array([[(b[0] + b[1]) / 2, (b[2] + b[3]) / 2, b[5]]]))) < 1.0)
    assert not w.warn_box.isVisible()                   # a sound calibration and pool: no warning
    # colour bar labels share one format
    bars = w.scene.plotter.scalar_bars
    assert bars["depth below plate (mm)"].GetLabelFormat() == "%.2f"
    # every figure, the stage times included, is visible without scrolling
    qtbot.wait(50)
    assert w.figures.verticalScrollBar().maximum() == 0
    assert w.figures.value_text("Surface", "Time") not in (None, "\u2014")
    # the history's time axis has its unit, no bare multiplier ("t (s) (x0.001)")
    ctx.frame_arrived.emit(f1)
    qtbot.waitUntil(lambda: bool(w.processed >= 2 or w.last_error), timeout=60000)
    for plot in (w.depth_plot, w.size_plot):
        label = plot.getAxis("bottom").labelString()
        assert "x0.001" not in label and "(ms)" in label, label


def test_single_image_source_offers_the_simulated_pool(qtbot, page, frames):
    ctx, w = page
    f0, _, _ = frames
    from core.frame import Frame

    ctx.frame_arrived.emit(Frame(0, 0.0, f0.image, None, {"source": "sim", "scene": "cell"}))
    qtbot.waitUntil(lambda: w.banner.isVisible(), timeout=5000)
    assert "single images" in w.banner_text.text()
    qtbot.mouseClick(w.banner_button, __import__("PySide6.QtCore", fromlist=["Qt"]).Qt.MouseButton.LeftButton)
    assert ctx.source_spec == "sim:pool"
    assert not w.banner.isVisible()


def test_wrong_dot_pitch_is_shown_as_a_warning(qtbot, page, frames, tmp_path):
    from core.calib.preset_stereo import PresetStereoCalibration
    from core.sim.weld_pool import ideal_preset_calibration

    ctx, w = page
    f0, _, _ = frames
    cal = ideal_preset_calibration()
    bad = PresetStereoCalibration(cal.planes_y_mm, 2.0, cal.a_min, cal.b_min, cal.grid_left, cal.grid_right,
                                  cal.image_size, cal.camera_ids, {"target": {"name": "dot_matrix_1mm", "pitch_mm": 2.0}})
    ctx.set_calibration("preset_stereo", bad.save(tmp_path / "pitch2.json"))
    ctx.frame_arrived.emit(f0)
    qtbot.waitUntil(lambda: bool(w.processed >= 1 or w.last_error), timeout=60000)
    assert not w.last_error, w.last_error
    assert w.result.depth_mm > 1.8 * f0.meta["truth"]["depth_mm"]      # the damage, against the truth
    assert w.warn_box.isVisible()
    text = w.warn_box.text()
    assert "dot_matrix_1mm" in text and "geometrically inconsistent" in text and "implausible" in text
