"""Scene3D under Xvfb: points render (non-blank grab), actors update in place, close is safe."""
from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv

from widgets.scene3d import Scene3D

pytestmark = pytest.mark.gl


def _red_pixels(img) -> int:
    a = np.asarray(img)
    return int(((a[..., 0] > 180) & (a[..., 1] < 80) & (a[..., 2] < 80)).sum())


def _grab_rgb(widget) -> np.ndarray:
    qimg = widget.grab().toImage().convertToFormat(qimg_format())
    w, h = qimg.width(), qimg.height()
    return np.frombuffer(qimg.constBits(), np.uint8, count=qimg.bytesPerLine() * h).reshape(h, qimg.bytesPerLine())[:, : w * 3].reshape(h, w, 3).copy()


def qimg_format():
    from PySide6.QtGui import QImage
    return QImage.Format.Format_RGB888


@pytest.fixture
def scene(qtbot):
    s = Scene3D(axes=False)
    qtbot.addWidget(s)
    s.resize(400, 300)
    s.show()
    qtbot.waitExposed(s)
    yield s
    s.close()


def test_points_render_and_grab_non_blank(scene, qtbot, rng):
    scene.render_now()
    blank = _grab_rgb(scene)
    assert _red_pixels(blank) == 0
    xyz = rng.uniform(-10, 10, size=(400, 3))
    scene.set_points("cloud", xyz, color="#ff0000", point_size=6)
    scene.reset_camera()
    scene.render_now()
    img = _grab_rgb(scene)
    assert _red_pixels(img) > 200, "points not visible in the grabbed 3-D view"
    assert img.std() > blank.std()
    # pyvista's own screenshot agrees
    shot = scene.screenshot()
    assert shot is not None and _red_pixels(shot) > 200


def test_named_actor_updated_in_place(scene, rng):
    scene.set_points("cloud", rng.normal(size=(100, 3)), scalars=np.arange(100.0))
    actor = scene.plotter.renderer.actors["cloud"]
    n_actors = len(scene.plotter.renderer.actors)
    new = rng.normal(size=(100, 3))
    scene.set_points("cloud", new, scalars=np.arange(100.0) * 2)
    assert scene.plotter.renderer.actors["cloud"] is actor
    assert len(scene.plotter.renderer.actors) == n_actors
    np.testing.assert_allclose(actor.mapper.dataset.points, new)
    assert actor.mapper.scalar_range == pytest.approx((0.0, 198.0))
    # a different size replaces the actor under the same name
    scene.set_points("cloud", rng.normal(size=(50, 3)))
    assert len(scene.plotter.renderer.actors) == n_actors
    assert scene.plotter.renderer.actors["cloud"].mapper.dataset.n_points == 50
    scene.set_mesh("plane", pv.Plane(i_size=5, j_size=5), color="#8899aa")
    assert scene.names() == ["cloud", "plane"]
    scene.remove("plane")
    assert "plane" not in scene.plotter.renderer.actors
    assert scene.names() == ["cloud"]


def test_close_is_idempotent_and_stops_rendering(qtbot, rng):
    s = Scene3D()
    qtbot.addWidget(s)
    s.show()
    qtbot.waitExposed(s)
    s.set_points("p", rng.normal(size=(10, 3)))
    s.close()
    s.close()
    assert s.closed
    s.set_points("p", rng.normal(size=(10, 3)))   # ignored, no crash
    s.request_render()
    qtbot.wait(60)
    assert s.screenshot() is None
