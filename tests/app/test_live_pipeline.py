"""The live laser pipeline in the GUI: simulated cell frames are measured (not copied from the
simulator's truth, which serves only as the independent reference here), in the reader thread
with a SourceRunner; Live labels its scan "measured"; Surface's live path works on frames whose
truth was deleted, with lost columns repaired and never counted as measured; Profile saves the
scan as a scan session; no thread is left behind."""
from __future__ import annotations

import copy
import json
import threading

import numpy as np
import pytest

import app.workers as workers
from app.context import AppContext
from app.live.laser_processor import LaserPipeline, laser_pipeline, spec_laser_kind
from app.source_runner import stop_all_readers

pytestmark = pytest.mark.gl

BAND = slice(640, 680)     # columns given a reflection (doubled line -> lost) near the bead crown


@pytest.fixture(scope="module")
def cell():
    from core.sim.cell import make_cell

    sc = make_cell()
    return sc, [sc.render(i) for i in range(8)]


def _reflected(frame, cols: slice = BAND):
    """A deep copy of ``frame`` whose image has a second, shifted line in ``cols`` (a reflection)."""
    f = copy.deepcopy(frame)
    img = f.image.astype(np.int32)
    v = np.asarray(f.meta["truth"]["stripe_v_px"], float)
    far = np.abs(np.arange(img.shape[0])[:, None] - v[None, :]) > 25
    add = np.where(far, 0.6 * np.roll(img, 200, axis=0), 0)
    img[:, cols] += add[:, cols].astype(np.int32)
    f.image = np.clip(img, 0, 255).astype(np.uint8)
    return f


def _without_truth(frame):
    f = copy.deepcopy(frame)
    del f.meta["truth"]
    return f


def _truth_dz(points: np.ndarray, truth_profile) -> np.ndarray:
    tw = np.asarray(truth_profile, float)
    o = np.argsort(points[:, 0])
    return np.interp(tw[:, 0], points[o, 0], points[o, 2], left=np.nan, right=np.nan) - tw[:, 2]


@pytest.fixture
def env(tmp_path, monkeypatch):
    monkeypatch.setenv("WELDSCOPE_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.setenv("WELDSCOPE_DATA_DIR", str(tmp_path / "data"))
    yield tmp_path
    workers.stop_all_tasks()
    assert stop_all_readers(20000)
    assert workers.live_tasks() == 0


def _save_calibrations(ctx, sc, folder):
    """Camera and light-plane files of the simulated rig (as the wizard would save them)."""
    from core.laser.plane import LightPlane, PlaneFit
    from core.laser.plane_file import light_plane_dict, save_light_plane

    cj = folder / "camera.json"
    cj.write_text(json.dumps({"schema_version": 1, "kind": "camera_intrinsics", **sc.camera.to_dict()}))
    n, d = sc.rig.light_plane_cam()
    fit = PlaneFit(LightPlane(n, d), 0.004, 0.01, 0.004, 100, 100, [], (10.0, 5.0), 40.0)
    lp = save_light_plane(folder / "plane.json", light_plane_dict(fit, sc.camera))
    ctx.set_calibration("camera", cj)
    ctx.set_calibration("light_plane", lp)


# ----------------------------------------------------------------------------------- pipeline
def test_frames_are_measured_and_agree_with_truth(qtbot, env, cell):
    sc, frames = cell
    ctx = AppContext()
    pipe = laser_pipeline(ctx)
    assert laser_pipeline(ctx) is pipe
    for fr in frames[::3]:
        f = copy.deepcopy(fr)
        lp = pipe.process(f)
        assert lp is not None and pipe.process(f) is lp            # once per frame
        m = f.meta
        pts = np.asarray(m["scan_points_mm"])
        assert pts.shape[1] == 3 and len(pts) > 1200
        assert np.nanmedian(np.abs(_truth_dz(pts, m["truth"]["profile_work_mm"]))) < 0.05
        prof = m["profile"]
        W = f.image.shape[1]
        assert all(len(prof[k]) == W for k in ("x_mm", "z_mm", "intensity", "flags"))
        assert m["laser"]["source"] == "simulator nominal" and m["laser"]["scan_frame"] == "travel"
        assert m["figures"]["Profile points"] == len(pts) and m["figures"]["Processing (ms)"] > 0
        assert 0 <= m["figures"]["Lost (%)"] < 2
    assert pipe.frames_processed == 3
    assert pipe.status_text().startswith("calibration: simulator nominal")


def test_non_laser_frames_are_not_measured(qtbot, env):
    from core.frame import Frame

    ctx = AppContext()
    pipe = laser_pipeline(ctx)
    f = Frame(0, 0.0, np.zeros((1024, 1280), np.uint8), meta={"scene": "light-plane"})
    assert pipe.process(f) is None and "scan_points_mm" not in f.meta
    g = Frame(0, 0.0, np.zeros((1024, 1280), np.uint8), meta={})      # a camera: needs calibration files
    assert pipe.process(g) is None and "profile" not in g.meta
    assert spec_laser_kind("sim") == ("sim", "cell") and spec_laser_kind("sim:pool")[0] == "other"
    assert spec_laser_kind("camera:0") == ("device", "")


class _FakeRunner:
    def __init__(self):
        self.processors = []
        self.spec = ""

    def add_processor(self, fn):
        if fn not in self.processors:
            self.processors.append(fn)

    def remove_processor(self, fn):
        self.processors = [f for f in self.processors if f != fn]

    def open(self, spec):
        self.spec = spec


def test_registration_follows_source_and_calibration(qtbot, env, cell):
    sc, frames = cell
    ctx = AppContext()
    runner = ctx._source_runner = _FakeRunner()
    runner.spec = "sim:cell"
    pipe = LaserPipeline(ctx)
    assert pipe.registered and runner.processors == [pipe.process]
    ctx.request_source("sim:light-plane")
    assert not pipe.registered and runner.processors == []
    ctx.request_source("camera:0")
    assert not pipe.registered and "calibrate the camera and the light plane" in pipe.status_text()
    rec = env / "rec"
    rec.mkdir()
    (rec / "manifest.json").write_text(json.dumps({"format": "weldscope-recording", "source": "sim:concave"}))
    ctx.request_source(f"replay:{rec}")
    assert pipe.registered
    ctx.request_source("camera:0")
    assert not pipe.registered
    _save_calibrations(ctx, sc, env)                       # calibration_changed: files -> a camera is measured
    assert pipe.registered and runner.processors == [pipe.process]
    f = copy.deepcopy(frames[2])
    pipe.process(f)
    assert f.meta["laser"]["source"] == "calibration files" and "plane.json" in f.meta["laser"]["calibration"]
    assert np.nanmedian(np.abs(_truth_dz(np.asarray(f.meta["scan_points_mm"]), f.meta["truth"]["profile_work_mm"]))) < 0.05
    # an image of another size than the calibration's: not measured, and said
    from core.frame import Frame

    assert pipe.process(Frame(1, 0.0, np.zeros((480, 640), np.uint8), meta={})) is None
    assert "640x480" in pipe.status_text() and pipe.status_text().startswith("not measured")


def test_reader_thread_measures_and_live_mode_says_measured(qtbot, show_page, env):
    """End to end: SourceRunner on sim:cell, Live mode registered: frames reach the GUI already
    measured (in the reader thread), the 3-D view shows the measured scan labelled "measured";
    the simulator truth is drawn only when asked, in its own colour."""
    from app.inspect.modes.live import TRUTH_COLOUR, LiveMode
    from app.source_runner import SourceRunner

    ctx = AppContext()
    runner = SourceRunner(ctx)
    live = LiveMode(ctx)
    show_page(live, (1300, 700))
    threads = []
    orig = live.pipeline.process

    def spy(frame):
        threads.append(threading.get_ident())
        return orig(frame)

    live.pipeline.process = spy
    got = []
    ctx.frame_arrived.connect(got.append)
    try:
        ctx.request_source("sim:cell")
        qtbot.waitUntil(lambda: len(got) >= 2 and live.scan.count > 0, timeout=40000)
        assert all("scan_points_mm" in f.meta and "profile" in f.meta for f in got)
        assert threads and threading.get_ident() not in threads           # never on the GUI thread
        live.update_scene()
        cap = live.caption_text()
        assert cap.startswith("scan: measured") and "simulator nominal" in cap
        assert "scan" in live.scene.names() and "truth" not in live.scene.names()
        assert "simulator truth" not in live.scan.kind
        live.truth_box.setChecked(True)
        live.update_scene()
        assert "truth" in live.scene.names() and "simulator truth" in live._caption
        actor = live.scene.plotter.renderer.actors["truth"]
        assert np.allclose(actor.prop.color.float_rgb, tuple(int(TRUTH_COLOUR[i:i + 2], 16) / 255 for i in (1, 3, 5)), atol=0.01)
        live.truth_box.setChecked(False)
        live.update_scene()
        assert "truth" not in live.scene.names()
        live.scene.render_now()
        live.grab().save(str(env / "live_mode.png"))
    finally:
        runner.shutdown(5000)
        live.close()
    assert runner.live_threads() == 0


# ----------------------------------------------------------------------------------- surface
def test_surface_live_path_uses_measured_profiles_without_truth(qtbot, show_page, env, cell, monkeypatch):
    import core.laser.repair as repair
    from app.inspect.modes.surface import REPAIRED_COLOUR, SurfacePage
    from core.laser.repair import MEASURED, REPAIRED

    sc, frames = cell
    calls = []
    real = repair.repair_profile

    def spy(x, z, intensity, *a, **kw):
        calls.append((np.isfinite(z), np.asarray(intensity, float)))
        return real(x, z, intensity, *a, **kw)

    monkeypatch.setattr(repair, "repair_profile", spy)
    ctx = AppContext()
    page = SurfacePage(ctx)
    show_page(page, (1300, 760))
    try:
        page.source_box.setCurrentIndex(1)
        page.method_box.setCurrentText("model")
        page.start_pass()
        fed = [_without_truth(_reflected(f)) for f in frames]
        for f in fed:
            assert "truth" not in f.meta
            ctx.frame_arrived.emit(f)
        qtbot.waitUntil(lambda: page.model is not None and page.model.n_rows == len(frames) and not page._busy
                        and not page._pending, timeout=30000)
        m = page.model
        grid = m.x_mm
        Z = np.array(m.z_rows)
        S = np.array(m.status_rows)
        ys = np.array([f.meta["encoder_mm"] for f in frames])
        zt = np.array([sc.work.height(grid, np.full(grid.size, y)) for y in ys])       # reference only
        meas = S == MEASURED
        assert np.median(np.abs(Z[meas] - zt[meas])) < 0.02
        # the reflected band is lost in every row; the model repair got the measured intensity there
        from core.laser.live import LiveProfiler, nominal_calibration_for

        lp = LiveProfiler(nominal_calibration_for("cell")).process(fed[0].image, encoder_mm=0.0)
        x0, x1 = lp.x_mm[BAND.start + 2], lp.x_mm[BAND.stop - 3]
        band = (grid > x0) & (grid < x1)
        assert not meas[:, band].any()                                     # never counted as measured
        assert calls and all(np.isfinite(inten[~ok & band]).all() for ok, inten in calls)
        rep = S == REPAIRED
        assert rep[:, band].sum() > 0 and not rep[:, ~band].sum() > rep[:, band].sum()
        assert np.median(np.abs(Z[rep] - zt[rep])) < 0.15
        page._dirty = True
        page._update_scene()
        assert "repaired" in page.scene.names()
        actor = page.scene.plotter.renderer.actors["repaired"]
        assert np.allclose(actor.prop.color.float_rgb, tuple(int(REPAIRED_COLOUR[i:i + 2], 16) / 255 for i in (1, 3, 5)),
                           atol=0.01)
        assert "lost points repaired" in page.live_summary() and "simulator nominal" in page.live_summary()
        ctx.source_changed.emit("sim:concave")           # another source: the pass is finished, not mixed
        assert not page._live and "Live pass ended: the source changed" in page.status.text()
        qtbot.waitUntil(lambda: not page._busy and not page._pending, timeout=30000)
        assert page.model.n_rows == len(frames)
    finally:
        page.shutdown()
        workers.stop_all_tasks()
        page.scene.close()


def test_surface_starts_a_live_pass_on_measured_frames(qtbot, show_page, env, cell):
    from app.inspect.modes.surface import SurfacePage

    sc, frames = cell
    ctx = AppContext()
    page = SurfacePage(ctx)
    show_page(page)
    try:
        assert page.source_box.currentIndex() == 0 and not page._live
        for f in frames[:3]:
            ctx.frame_arrived.emit(_without_truth(f))
        assert page._live and page.source_box.currentIndex() == 1
        qtbot.waitUntil(lambda: page.model is not None and page.model.n_rows >= 1 and not page._busy, timeout=30000)
    finally:
        page.shutdown()
        workers.stop_all_tasks()
        page.scene.close()


# ----------------------------------------------------------------------------------- profile: save
def test_profile_mode_saves_the_scan_as_a_scan_session(qtbot, show_page, env, cell):
    from app.inspect.modes.profile import ProfileModePage
    from core.io.catalog import Catalog
    from core.io.scan_session import open_scan_session

    sc, frames = cell
    ctx = AppContext()
    page = ProfileModePage(ctx)
    show_page(page, (1300, 700))
    try:
        page.update_views()
        assert not page.save_button.isEnabled() and "Nothing to save" in page.save_button.toolTip()
        for f in frames:
            ctx.frame_arrived.emit(_reflected(f))
        page.update_views()
        assert page.save_button.isEnabled()
        folder = env / "data" / "scans" / "s1"
        assert page.save_scan(folder)
        qtbot.waitUntil(lambda: page.last_saved is not None, timeout=30000)
        info = page.last_saved
        assert "error" not in info, info
        s = open_scan_session(folder)
        assert s.frame == "sensor" and s.points is not None and s.repaired is not None
        assert len(s.points) == info["points"] and int(s.repaired.sum()) == info["repaired"]
        meas = s.points[~s.repaired]
        assert np.median(np.abs(meas[:, 2] - sc.work.height(meas[:, 0], meas[:, 1]))) < 0.02
        assert s.heightmap is not None and s.heightmap.dx_mm == 0.05 and s.heightmap.shape[0] == len(frames)
        assert s.repaired_mask is not None and s.repaired_mask.shape == s.heightmap.shape
        assert s.report is not None or s.manifest.get("analysis_error")
        assert "simulator nominal" in s.manifest["notes"]
        rows = Catalog(env / "data" / "catalog.sqlite").list("scan")
        assert [r for r in rows if str(folder.resolve()) in str(r.path if hasattr(r, "path") else r["path"])]
    finally:
        workers.stop_all_tasks()
        page.close()
