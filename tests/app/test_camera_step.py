"""The wizard's camera page end to end: live hand-held board -> auto-capture, folder load,
solve in a worker, per-view chart and residuals, undistortion, save, verify."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from app.context import AppContext
from app.workers import live_tasks, stop_all_tasks
from calibration_targets.spec import find_target
from core.camera import CameraModel
from core.sim.board import default_distance_range, make_board_scene, random_board_poses, render_board

CAM = CameraModel.from_sensor(12.0, 5.2, (800, 640), dist=np.array([-0.15, 0.05, 0, 0, 0]), principal_offset_px=(4, -3))


@pytest.fixture
def ctx(tmp_path, monkeypatch):
    monkeypatch.setenv("WELDSCOPE_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.setenv("WELDSCOPE_DATA_DIR", str(tmp_path / "data"))
    c = AppContext()
    yield c
    assert stop_all_tasks(5000)


@pytest.fixture
def page(qtbot, ctx):
    from app.calibrate.steps.camera import STEP

    assert STEP.key == "camera" and STEP.order == 10
    w = STEP.factory(ctx)
    qtbot.addWidget(w)
    w.resize(1500, 950)
    w.show()
    yield w
    w.close()


def _idle(page):
    return all(t is None or not t.running for t in (page._task, page._live_task, page._cap_task))


def test_camera_page_end_to_end(qtbot, ctx, page, tmp_path):
    spec = find_target("chessboard_9x6_7mm")
    assert page.spec == spec
    # hold each pose for 1.5 s of frames: the live detector may skip a frame while it is busy
    scene = make_board_scene(seed=4, camera=CAM, spec=spec, n_poses=4, hold_frames=15, move_frames=3, supersample=1,
                             fps=10.0)
    # --- live: the hand holds the board still at 4 poses; one auto-capture each
    for i in range(4 * scene.period):
        ctx.frame_arrived.emit(scene.render(i))
        qtbot.waitUntil(lambda: _idle(page), timeout=10000)
    assert len(page.views) == 4, page.status.text()
    assert all(v["source"] == "auto" for v in page.views)
    assert page.hint.text() and "Hold the board" not in page.hint.text()
    assert page.coverage_map.counts.sum() > 0
    # manual capture of the last frame also works
    page.capture_now()
    qtbot.waitUntil(lambda: _idle(page), timeout=10000)
    assert len(page.views) == 5 and page.views[-1]["source"] == "button"

    # --- a folder of 10 more views of the same camera, one unreadable file
    folder = tmp_path / "imgs"
    folder.mkdir()
    rng = np.random.default_rng(9)
    for k, T in enumerate(random_board_poses(CAM, spec, 10, rng, tilt_deg=(15, 45),
                                             distance_mm=default_distance_range(CAM, spec, (0.5, 0.85)))):
        img, _ = render_board(CAM, T, spec, rng=rng, blur_sigma_px=0.7, background="room", supersample=1)
        cv2.imwrite(str(folder / f"f{k:02d}.png"), img)
    page.load_folder(folder)
    qtbot.waitUntil(lambda: _idle(page), timeout=30000)
    assert len(page.views) == 15, page.status.text()

    # --- solve in a worker
    page.solve()
    assert page._task is not None
    qtbot.waitUntil(lambda: page.result is not None, timeout=30000)
    qtbot.waitUntil(lambda: _idle(page), timeout=5000)
    res = page.result
    assert res.rms_px < 0.15
    assert abs(res.camera.fx - CAM.fx) / CAM.fx < 0.005
    assert "RMS" in page.result_label.text() and "&plusmn;" in page.result_label.text()
    assert page.save_btn.isEnabled() and len(page.chart.errors) == 15

    # --- click a bar: that view with its residual vectors
    page.chart.bar_clicked.emit(3)
    from widgets.image_view import Polyline
    assert any(isinstance(o, Polyline) for o in page.result_view.overlays())
    assert page.chart.selected == 3 and page.chart.index_at(3.1) == 3 and page.chart.index_at(3.5) is None
    page.undistort_box.setChecked(True)
    assert "undistorted" in page.view_caption.text()
    page.undistort_box.setChecked(False)

    page.grab().save("/tmp/camera_step.png")
    _check_layout_fits(qtbot, page, res)

    # --- a smeared view is rejected by the solve; one click removes it and re-solves
    from core.calib.detect import Detection
    bad = page.views[7]
    d = bad["det"]
    smeared = Detection(True, d.image_points + np.random.default_rng(3).normal(0, 2.0, d.image_points.shape),
                        d.object_points, d.point_ids, d.image_size)
    assert page.add_view("smeared.png", bad["image"], smeared)
    page.solve()
    qtbot.waitUntil(lambda: page.result is not None and _idle(page), timeout=30000)
    assert [v.name for v in page.result.rejected] == ["smeared.png"]
    assert page.outlier_btn.isEnabled()
    page.remove_outliers()
    qtbot.waitUntil(lambda: page.result is not None and _idle(page), timeout=30000)
    assert len(page.views) == 15 and "smeared.png" not in [v["name"] for v in page.views]
    assert not page.result.rejected
    res = page.result

    # --- save (atomic) and registration with the context
    out = tmp_path / "cal" / "camera.json"
    assert page.save(out) == out
    assert ctx.calibration_path("camera") == out.resolve()
    doc = json.loads(out.read_text())
    assert doc["schema_version"] == 1 and doc["image_size"] == [800, 640] and len(doc["views_used"]) == len(res.used)
    assert ctx.load_camera().size == (800, 640)

    # --- verify on fresh views without re-solving
    page.clear_views()
    # clearing the views clears the result: no chart, no image of a view that is gone (QA defect 5)
    assert page.result_view.image_size() is None and not page.result_view.overlays()
    assert len(page.chart.errors) == 0 and "&plusmn;" not in page.result_label.text()
    from core.calib.detect import detect_target
    for k, T in enumerate(random_board_poses(CAM, spec, 2, np.random.default_rng(99), tilt_deg=(20, 40))):
        img, _ = render_board(CAM, T, spec, rng=rng, blur_sigma_px=0.7, supersample=1)
        assert page.add_view(f"new{k}.png", img, detect_target(img, spec))
    page.verify_file(out)
    qtbot.waitUntil(lambda: page.verify_result is not None, timeout=10000)
    qtbot.waitUntil(lambda: _idle(page), timeout=5000)
    assert page.verify_result.rms_px < 0.2 and "Verify" in page.result_label.text()
    assert page.result is None  # verifying never re-solves
    # QA defect 5: the image shows a verified view with its residuals, not a view of the earlier solve
    assert len(page.chart.errors) == 2 and page._shown_view == 0 and page.chart.selected == 0
    new0 = page.views[0]
    assert page.view_caption.text().startswith("new0.png: ") and "px RMS" in page.view_caption.text()
    assert page.result_view.image_size() == (new0["image"].shape[1], new0["image"].shape[0])
    shown = page.result_view._pending if page.result_view._pending is not None else page.result_view._array
    assert shown is not None and np.array_equal(np.asarray(shown), new0["image"])
    lines = [o for o in page.result_view.overlays() if isinstance(o, Polyline)]
    vr = next(v for v in page.verify_result.views if v.name == "new0.png")
    assert len(lines) == 1 and np.allclose(lines[0].xy[0::3], vr.image_points)   # its own residual vectors
    page.chart.bar_clicked.emit(1)
    assert page.view_caption.text().startswith("new1.png: ")
    # adding a view makes the verification stale: its figures are no longer shown
    img, _ = render_board(CAM, random_board_poses(CAM, spec, 1, np.random.default_rng(5), tilt_deg=(20, 40))[0],
                          spec, rng=rng, blur_sigma_px=0.7, supersample=1)
    assert page.add_view("new2.png", img, detect_target(img, spec))
    assert page.verify_result is None and len(page.chart.errors) == 0 and page.result_view.image_size() is None


def _visible_in(page, w) -> bool:
    """Widget ``w`` lies wholly inside ``page`` and is not clipped by a scroll area."""
    from PySide6.QtCore import QRect

    top_left = w.mapTo(page, w.rect().topLeft())
    return w.isVisible() and page.rect().contains(QRect(top_left, w.size())) and \
        w.visibleRegion().boundingRect().size() == w.size()


def _check_layout_fits(qtbot, page, res):
    """QA note 8: at the size the main window gives the page on a 1600x1000 screen, Solve, Save
    and Verify are on screen without scrolling, every control can be scrolled to, and the
    standard-deviation table is shown whole on the Result tab."""
    size = page.size()
    page.resize(1190, 780)
    qtbot.wait(100)
    for b in (page.solve_btn, page.cancel_btn, page.outlier_btn, page.save_btn, page.verify_btn, page.progress,
              page.model_box, page.camera_id):
        assert _visible_in(page, b), b.text() if hasattr(b, "text") else b
    # the controls above Solve are in a scroll area: each can be scrolled into view
    sc = page.controls_scroll
    for w in (page.target_box, page.sim_btn, page.print_btn, page.capture_btn, page.folder_btn, page.clear_btn,
              page.auto_box, page.view_list):
        sc.ensureWidgetVisible(w, 0, 0)
        qtbot.wait(10)
        assert w.visibleRegion().boundingRect().height() >= min(w.height(), sc.viewport().height()) - 1, w
    # every solved parameter and its standard deviation is in the result text, and the text is
    # not cut off: its scroll area shows all of it (the tab gives it the height it needs)
    text = page.result_label.text()
    names = [n for n, _ in page._params(res) if n in res.std_intrinsics]
    assert len(names) >= 8 and all(f"<b>{n}</b>" in text for n in names)
    import re
    assert len(re.findall(r"&plusmn; [-\d.]+(?:e-?\d+)?<", text)) == len(names)     # one sigma per parameter
    lab, scr = page.result_label, page.result_scroll
    qtbot.waitUntil(lambda: lab.heightForWidth(scr.viewport().width()) <= scr.viewport().height(), timeout=3000)
    assert lab.sizeHint().width() <= scr.viewport().width() + 1     # no column cut off at the right
    assert page.tabs.currentIndex() == 1 and lab.visibleRegion().boundingRect().height() >= lab.heightForWidth(lab.width())
    page.grab().save("/tmp/camera_step_1600x1000.png")
    page.resize(size)
    qtbot.wait(50)


def test_context_load_camera_checks_the_file(qtbot, ctx, tmp_path):
    """QA note 8: AppContext.load_camera() applies load_camera_calibration's checks and says
    what is wrong with the file (status bar message + the error), None when nothing is set."""
    from core.calib.camera_file import SCHEMA_VERSION
    from core.errors import CompatibilityError, InputError

    assert ctx.load_camera() is None
    good = {"schema_version": SCHEMA_VERSION, "kind": "camera_intrinsics", "image_size": [800, 640],
            "camera_matrix": CAM.K.tolist(), "dist_coeffs": CAM.dist.tolist(), "camera_id": "cam"}
    path = tmp_path / "camera.json"
    path.write_text(json.dumps(good))
    ctx.set_calibration("camera", path)
    cam = ctx.load_camera()
    assert cam.size == (800, 640) and np.allclose(cam.K, CAM.K)
    messages = []
    ctx.status_message.connect(messages.append)
    for doc, err, words in [({**good, "schema_version": 7}, CompatibilityError, "schema_version 7"),
                            ({k: v for k, v in good.items() if k != "schema_version"}, InputError, "no schema_version"),
                            ({**good, "image_size": [800]}, InputError, "image_size"),
                            ({**good, "camera_matrix": [[0, 0, 0]]}, InputError, "camera_matrix"),
                            ({**good, "kind": "light_plane"}, InputError, "not a camera calibration")]:
        path.write_text(json.dumps(doc))
        with pytest.raises(err, match=words) as info:
            ctx.load_camera()
        assert str(path) in str(info.value)
        assert messages and str(info.value) in messages[-1]
    path.write_text("{ not json")
    with pytest.raises(InputError, match="cannot be read"):
        ctx.load_camera()


def test_print_target_states_the_page(qtbot, ctx, page, tmp_path, monkeypatch):
    """Print target...: the page size, the paper it fits, a warning when larger than A4 (QA defect 7)."""
    from PySide6.QtWidgets import QFileDialog

    out = tmp_path / "board.svg"
    monkeypatch.setattr(QFileDialog, "getSaveFileName", staticmethod(lambda *a, **k: (str(out), "")))
    page._print_target()                                   # chessboard_9x6_7mm: a small page
    assert out.exists() and "A4 landscape" in page.status.text() and "Warning" not in page.status.text()
    assert "print at 100 %" in page.status.text().lower()
    page.set_target_name("chessboard_6x8_40mm")            # 7 x 9 squares of 40 mm: wider than A3 portrait
    x0, _, x1, _ = page.spec.sheet_extent_mm()
    assert x1 - x0 == pytest.approx(7 * 40 + 2 * page.spec.quiet_mm)
    page._print_target()
    assert f"page {x1 - x0 + 12.5:.1f} x" in page.status.text() and "A2 portrait" in page.status.text()
    assert "Warning" in page.status.text() and "larger than A4" in page.status.text()


def test_damaged_camera_file_is_reported_by_the_page(qtbot, ctx, page, tmp_path):
    path = tmp_path / "camera.json"
    path.write_text(json.dumps({"camera_matrix": CAM.K.tolist(), "dist_coeffs": [0, 0, 0, 0, 0],
                                "image_size": [800, 640]}))        # no schema_version
    ctx.set_calibration("camera", path)
    spec = page.spec
    from core.calib.detect import detect_target
    T = random_board_poses(CAM, spec, 1, np.random.default_rng(2))[0]
    img, _ = render_board(CAM, T, spec)
    assert page.add_view("a.png", img, detect_target(img, spec))      # the views still work
    assert "no schema_version" in page.status.text() and str(path) in page.status.text()


def test_camera_page_refuses_bad_input(qtbot, ctx, page, tmp_path):
    page.load_folder(tmp_path / "nowhere")
    qtbot.waitUntil(lambda: _idle(page), timeout=5000)
    assert "does not exist" in page.status.text()
    page.solve()
    assert "No views" in page.status.text()
    # a view of another size than the held ones is refused with both sizes named
    spec = page.spec
    from core.calib.detect import detect_target
    T = random_board_poses(CAM, spec, 1, np.random.default_rng(1))[0]
    img, _ = render_board(CAM, T, spec)
    assert page.add_view("a.png", img, detect_target(img, spec))
    small = cv2.resize(img, (640, 512))
    assert not page.add_view("b.png", small, detect_target(small, spec))
    assert "640x512" in page.status.text() and "800x640" in page.status.text()
    assert live_tasks() == 0 or stop_all_tasks(3000)


def test_live_guidance_is_never_cut_off(qtbot, ctx, page):
    """The live guidance is a word-wrapped line above the image, not an overlay cut at the image edge."""
    from core.frame import Frame
    from widgets.image_view import Text

    page.resize(900, 700)                          # narrower than the main window gives the page
    qtbot.wait(50)
    ctx.source_spec = "sim"                        # the simulated cell: no board in view
    ctx.frame_arrived.emit(Frame(0, 0.0, np.full((640, 800), 90, np.uint8)))
    qtbot.waitUntil(lambda: _idle(page) and page.live_banner.text() != "", timeout=10000)
    msg = page.live_banner.text()
    assert msg == "No board in view: press 'Simulated board' for the simulated hand-held board."
    assert not [o for o in page.live_view.overlays() if isinstance(o, Text)]
    b = page.live_banner
    assert b.wordWrap() and b.isVisible()
    assert b.fontMetrics().horizontalAdvance(msg) > b.width()      # the sentence needs more than one line here ...
    # ... and every wrapped line is shown once the layout has settled after the text changed
    qtbot.waitUntil(lambda: b.heightForWidth(b.width()) <= b.height() + 1, timeout=3000)
