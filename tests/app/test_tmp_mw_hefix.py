import numpy as np, pytest
import app.workers as workers
pytestmark = pytest.mark.gl

def test_layout_mw(qtbot, tmp_path, monkeypatch):
    monkeypatch.setenv("WELDSCOPE_CONFIG_DIR", str(tmp_path / "c")); monkeypatch.setenv("WELDSCOPE_DATA_DIR", str(tmp_path / "d"))
    from app.context import AppContext
    from app.main_window import MainWindow
    from core.calib import hand_eye as he
    from core.sim.hand_eye_scene import corner_observations
    from core.calib.detect import Detection
    from app.calibrate.steps.hand_eye import Capture
    win = MainWindow(AppContext(), persist=False); qtbot.addWidget(win); win.resize(1600, 1000)
    win.show_workspace("calibrate"); win.calibrate.select_step("hand_eye"); win.show(); qtbot.waitExposed(win)
    p = win.calibrate._pages["hand_eye"]
    sc = p.scene
    Tb, img, obj = corner_observations(sc, 0.05, np.random.default_rng(0))
    for k,(T,i,o) in enumerate(zip(Tb,img,obj)):
        p.captures.append(Capture(np.zeros((1024,1280),np.uint8), T, Detection(True,i,o,np.arange(len(i)),(1280,1024),name=f"p{k}"), k, f"pose {k+1}", "x"))
    res = he.calibrate_hand_eye(Tb, [he.BoardView(i, o) for i, o in zip(img, obj)], sc.camera)
    p._solved(res); qtbot.wait(200)
    before = p.tabs.width()
    p.tabs.setCurrentIndex(1); qtbot.waitUntil(lambda: p._scene3d is not None, timeout=5000); qtbot.wait(500)
    bar = p.tabs.tabBar()
    clipped = [p.tabs.tabText(i) for i in range(p.tabs.count()) if bar.tabRect(i).right() > bar.width() or bar.tabRect(i).width() < bar.fontMetrics().horizontalAdvance(p.tabs.tabText(i))]
    print("centre before/after", before, p.tabs.width(), "clipped", clipped, "page", p.width())
    win.grab().save(str(tmp_path.parent / "mw.png"))
    workers.stop_all_tasks(); win.shutdown(); win.close()
    assert p.tabs.width() >= 450 and not clipped
