"""ImageView: display, uint16 scaling, BGR order, overlays, clicks in image px, zoom, frame dropping.

Pure QPainter, so these run on any Qt platform (offscreen or Xvfb)."""
from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import QPoint, Qt
from PySide6.QtGui import QColor

from widgets.image_view import ImageView, Points, Polyline, Rect, Text, to_display_array


@pytest.fixture
def view(qtbot):
    v = ImageView()
    qtbot.addWidget(v)
    v.resize(640, 512)
    v.show()
    qtbot.waitExposed(v)
    return v


def _pixel(view: ImageView, u: float, v: float) -> QColor:
    img = view.grab().toImage()
    p = view.map_from_image(u, v)
    ratio = img.devicePixelRatio()
    return img.pixelColor(int(p.x() * ratio), int(p.y() * ratio))


def test_uint16_scaled_by_bit_depth():
    a = np.arange(0, 4096, dtype=np.uint16).reshape(64, 64)  # 12-bit data
    d = to_display_array(a)
    assert d.dtype == np.uint8
    np.testing.assert_array_equal(d, (a >> 4).astype(np.uint8))
    full = np.array([[0, 65535]], dtype=np.uint16)
    assert to_display_array(full).tolist() == [[0, 255]]


def test_grey_pixels_land_where_expected(view, qtbot):
    img = np.zeros((1024, 1280), np.uint8)
    img[500:540, 900:960] = 255          # a bright block centred near (929.5, 519.5)
    view.set_image(img)
    qtbot.wait(10)
    assert view.image_size() == (1280, 1024)
    assert _pixel(view, 930, 520).value() > 200
    assert _pixel(view, 300, 300).value() < 30
    # aspect is kept: scale is the same along both axes
    p0, p1 = view.map_from_image(0, 0), view.map_from_image(1279, 1023)
    sx, sy = (p1.x() - p0.x()) / 1279, (p1.y() - p0.y()) / 1023
    assert sx == pytest.approx(sy, rel=1e-9)
    assert sx == pytest.approx(min(640 / 1280, 512 / 1024), rel=1e-6)


def test_bgr_order(view, qtbot):
    img = np.zeros((100, 200, 3), np.uint8)
    img[:, :100] = (0, 0, 255)    # BGR red on the left
    img[:, 100:] = (255, 0, 0)    # BGR blue on the right
    view.set_image(img)
    qtbot.wait(10)
    left, right = _pixel(view, 50, 50), _pixel(view, 150, 50)
    assert left.red() > 200 and left.blue() < 50
    assert right.blue() > 200 and right.red() < 50


def test_overlays_drawn_in_image_coordinates(view, qtbot):
    view.set_image(np.zeros((1024, 1280), np.uint8))
    view.set_overlays([
        Points(np.array([[200.0, 300.0]]), color="#00ff00", size=8),
        Polyline(np.array([[600.0, 100.0], [600.0, 900.0]]), color="#ff0000", width=3),
        Rect(1000, 700, 200, 200, "#0000ff"),
        Text(50, 900, "ROI", "#ffffff"),
    ])
    qtbot.wait(10)
    g = _pixel(view, 200, 300)
    assert g.green() > 200 and g.red() < 80
    r = _pixel(view, 600, 500)
    assert r.red() > 200 and r.green() < 80
    b = _pixel(view, 1000, 800)     # left edge of the rectangle
    assert b.blue() > 200
    assert _pixel(view, 1100, 800).value() < 30   # inside the rectangle: no fill


def test_click_reports_image_pixels(view, qtbot):
    view.set_image(np.zeros((1024, 1280), np.uint8))
    qtbot.wait(10)
    target = view.map_from_image(321.0, 654.0)
    with qtbot.waitSignal(view.clicked, timeout=1000) as sig:
        qtbot.mouseClick(view, Qt.MouseButton.LeftButton, pos=QPoint(round(target.x()), round(target.y())))
    u, v = sig.args
    tol = 1.0 / (512 / 1024) / 2 + 0.01   # half a screen pixel in image px
    assert abs(u - 321.0) <= tol and abs(v - 654.0) <= tol


def test_zoom_keeps_anchor_under_cursor(view, qtbot):
    view.set_image(np.zeros((1024, 1280), np.uint8))
    qtbot.wait(10)
    before = view.map_from_image(400, 300)
    view.set_zoom(4.0, anchor_px=(400, 300))
    after = view.map_from_image(400, 300)
    assert view.zoom() == 4.0
    assert abs(before.x() - after.x()) < 1e-6 and abs(before.y() - after.y()) < 1e-6
    p0, p1 = view.map_from_image(0, 0), view.map_from_image(100, 0)
    assert (p1.x() - p0.x()) / 100 == pytest.approx(4 * 0.5)
    view.reset_view()
    assert view.zoom() == 1.0


def test_drops_frames_when_painting_is_behind(view, qtbot):
    painted0 = view.frames_painted
    for i in range(10):
        view.set_image(np.full((64, 80), i * 20, np.uint8))   # no event loop in between
    qtbot.wait(50)
    assert view.frames_painted - painted0 == 1            # only the newest was converted
    assert view.frames_dropped >= 9
    assert _pixel(view, 40, 32).value() == pytest.approx(180, abs=2)
