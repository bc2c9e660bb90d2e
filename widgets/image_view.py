"""ImageView: a fast live image display with zoom, pan and overlays in image pixels.

    view = ImageView()
    view.set_image(frame.image)                      # HxW grey or HxWx3 BGR, uint8 or uint16
    view.set_overlays([Points(xy, "#00ff00", 4), Polyline(xy, "#ffcc00", 2),
                       Rect(10, 10, 50, 30, "#ff0000"), Text(12, 8, "ROI", "#ffffff")])
    view.clicked.connect(lambda u, v: ...)           # image px (u = column, v = row)

Coordinates: every overlay and the ``clicked`` signal use image coordinates (u, v) =
(column, row) in px with the origin at the **centre** of the top-left pixel, as in core/.
A ``Rect(x, y, w, h)`` spans from (x, y) to (x + w, y + h) in those coordinates.

Behaviour:
- the image keeps its aspect ratio and fits the widget; the mouse wheel zooms about the
  cursor, a left or middle drag pans, a double click returns to "fit";
- a short left click (mouse moved < 4 px) emits ``clicked(u_px, v_px)``;
- ``set_image`` only stores the newest array and schedules a repaint, so if painting falls
  behind the source, intermediate frames are dropped instead of queued (``frames_dropped``);
- uint16 images are shown scaled by their bit depth (the smallest of 8..16 bits that holds
  the frame's maximum), so 10/12-bit cameras use the full grey range without flicker.

Pure Qt (QPainter); no OpenGL, so it works on the ``offscreen`` platform.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, Union

import cv2
import numpy as np
import shiboken6
from PySide6.QtCore import QPointF, QRectF, Qt, Signal
from PySide6.QtGui import QColor, QFont, QImage, QPainter, QPen, QPolygonF
from PySide6.QtWidgets import QSizePolicy, QWidget


# --------------------------------------------------------------------------- overlays
@dataclass
class Points:
    """Dots at image coordinates ``xy`` (N x 2, px); ``size`` is the dot diameter in screen px."""

    xy: np.ndarray
    color: str = "#00ff00"
    size: float = 4


@dataclass
class Polyline:
    """A line through ``xy`` (N x 2, image px; NaN rows break it); ``width`` in screen px.
    Colours may carry alpha as "#AARRGGBB"."""

    xy: np.ndarray
    color: str = "#ffcc00"
    width: float = 1
    closed: bool = False
    dashed: bool = False


@dataclass
class Rect:
    """Rectangle from (x, y) to (x + w, y + h) in image px; outline ``width`` in screen px."""

    x: float
    y: float
    w: float
    h: float
    color: str = "#ff3030"
    width: float = 2


@dataclass
class Text:
    """A label whose top-left corner sits at image point (x, y); ``size`` in points."""

    x: float
    y: float
    text: str
    color: str = "#ffffff"
    size: float = 11


Overlay = Union[Points, Polyline, Rect, Text]


# --------------------------------------------------------------------------- helpers
def to_display_array(image: np.ndarray) -> np.ndarray:
    """uint8 grey (HxW) or BGR (HxWx3) C-contiguous array for display.

    uint16 is shifted down by its bit depth (8..16 bits chosen from the frame's maximum);
    float is mapped from [0, 1] (or its min..max when outside); a 4th channel is dropped.
    """
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim == 3 and a.shape[2] == 4:
        a = a[:, :, :3]
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] != 3):
        raise ValueError(f"ImageView shows HxW or HxWx3 images, got shape {a.shape}")
    if a.dtype == np.uint8:
        pass
    elif a.dtype == np.uint16:
        peak = int(a.max()) if a.size else 0
        shift = max(8, peak.bit_length()) - 8
        a = (a >> shift).astype(np.uint8)
    elif a.dtype == np.bool_:
        a = a.astype(np.uint8) * 255
    else:
        f = a.astype(np.float32)
        lo, hi = (0.0, 1.0) if (f.size and f.min() >= 0 and f.max() <= 1) else (float(f.min()), float(f.max()))
        a = np.clip((f - lo) * (255.0 / max(hi - lo, 1e-12)), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(a)


def _qimage(a: np.ndarray) -> QImage:
    h, w = a.shape[:2]
    fmt = QImage.Format.Format_Grayscale8 if a.ndim == 2 else QImage.Format.Format_BGR888
    return QImage(a.data, w, h, a.strides[0], fmt)  # caller keeps ``a`` alive


def _polygon(xy: np.ndarray) -> QPolygonF:
    """QPolygonF filled from an N x 2 float array without a Python loop."""
    pts = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
    poly = QPolygonF()
    poly.resize(len(pts))
    if len(pts):
        buf = shiboken6.VoidPtr(poly.data(), pts.nbytes, True)
        np.frombuffer(buf, dtype=np.float64).reshape(-1, 2)[:] = pts
    return poly


# --------------------------------------------------------------------------- widget
class ImageView(QWidget):
    """Live image display; see the module docstring."""

    clicked = Signal(float, float)

    def __init__(self, parent: QWidget | None = None, placeholder: str = "No image") -> None:
        super().__init__(parent)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.setMinimumSize(160, 120)
        self.setMouseTracking(True)
        self.setAttribute(Qt.WidgetAttribute.WA_OpaquePaintEvent, True)
        self.placeholder = placeholder
        self._pending: np.ndarray | None = None     # newest array, not yet converted
        self._array: np.ndarray | None = None       # displayed uint8 array (kept alive for QImage)
        self._qimg: QImage | None = None
        self._small: np.ndarray | None = None        # downscaled copy for display (cached)
        self._small_q: QImage | None = None
        self._small_key: tuple | None = None
        self._size: tuple[int, int] | None = None   # (w, h) px of the displayed image
        self._overlays: list[Overlay] = []
        self._zoom = 1.0                             # 1 = fit to the widget
        self._center: tuple[float, float] | None = None  # view centre in image edge coords
        self._press: QPointF | None = None
        self._press_center: tuple[float, float] | None = None
        self._dragging = False
        self._hover: tuple[float, float] | None = None
        self.frames_received = 0
        self.frames_painted = 0

    # ------------------------------------------------------------------ public API
    def set_image(self, image: np.ndarray | None) -> None:
        """Show ``image`` (HxW grey or HxWx3 BGR, uint8 or uint16). Cheap: conversion happens
        at paint time, and only for the newest image."""
        self.frames_received += 1
        if image is None:
            self._pending, self._array, self._qimg, self._size = None, None, None, None
        else:
            self._pending = image
        self.update()

    def set_overlays(self, overlays: Sequence[Overlay]) -> None:
        """Replace the overlays (image px coordinates)."""
        self._overlays = list(overlays)
        self.update()

    def overlays(self) -> list[Overlay]:
        return list(self._overlays)

    def clear(self) -> None:
        self.set_image(None)
        self.set_overlays([])

    def image_size(self) -> tuple[int, int] | None:
        """(width, height) in px of the image shown (or about to be shown)."""
        if self._pending is not None:
            h, w = self._pending.shape[:2]
            return (w, h)
        return self._size

    @property
    def frames_dropped(self) -> int:
        """Images replaced before they were painted."""
        return max(0, self.frames_received - self.frames_painted)

    def reset_view(self) -> None:
        """Back to "fit the whole image"."""
        self._zoom, self._center = 1.0, None
        self.update()

    def zoom(self) -> float:
        return self._zoom

    def set_zoom(self, zoom: float, anchor_px: tuple[float, float] | None = None) -> None:
        """Zoom relative to fit (1 = fit, clamped to 1..64), keeping image point ``anchor_px``
        (u, v) under the same screen position when given."""
        size = self.image_size()
        if size is None:
            return
        zoom = float(min(64.0, max(1.0, zoom)))
        if anchor_px is None:
            self._zoom = zoom
            self._clamp_center()
            self.update()
            return
        screen = self.map_from_image(*anchor_px)
        self._zoom = zoom
        s, _, _ = self._geometry()
        # choose the centre so that anchor maps to the same screen point
        cx = anchor_px[0] + 0.5 - (screen.x() - self.width() / 2) / s
        cy = anchor_px[1] + 0.5 - (screen.y() - self.height() / 2) / s
        self._center = (cx, cy)
        self._clamp_center()
        self.update()

    def map_to_image(self, pos: QPointF) -> tuple[float, float] | None:
        """Widget position -> image (u, v) px, or None when no image is shown."""
        g = self._geometry()
        if g is None:
            return None
        s, ox, oy = g
        return ((pos.x() - ox) / s - 0.5, (pos.y() - oy) / s - 0.5)

    def map_from_image(self, u: float, v: float) -> QPointF:
        """Image (u, v) px -> widget position."""
        g = self._geometry()
        if g is None:
            return QPointF(0.0, 0.0)
        s, ox, oy = g
        return QPointF(ox + (u + 0.5) * s, oy + (v + 0.5) * s)

    # ------------------------------------------------------------------ geometry
    def _geometry(self) -> tuple[float, float, float] | None:
        """(scale screen px per image px, offset x, offset y) of image edge coords."""
        size = self.image_size()
        if size is None or self.width() <= 0 or self.height() <= 0:
            return None
        w, h = size
        fit = min(self.width() / w, self.height() / h)
        s = fit * self._zoom
        cx, cy = self._center if self._center is not None else (w / 2, h / 2)
        return s, self.width() / 2 - cx * s, self.height() / 2 - cy * s

    def _clamp_center(self) -> None:
        size = self.image_size()
        if size is None:
            return
        w, h = size
        if self._zoom <= 1.0:
            self._center = None
            return
        fit = min(self.width() / w, self.height() / h)
        s = fit * self._zoom
        cx, cy = self._center if self._center is not None else (w / 2, h / 2)
        half_w, half_h = self.width() / (2 * s), self.height() / (2 * s)
        cx = w / 2 if half_w * 2 >= w else min(max(cx, half_w), w - half_w)
        cy = h / 2 if half_h * 2 >= h else min(max(cy, half_h), h - half_h)
        self._center = (cx, cy)

    # ------------------------------------------------------------------ painting
    def _take_pending(self) -> None:
        if self._pending is None:
            return
        a = to_display_array(self._pending)
        self._pending = None
        self._array = a
        self._qimg = _qimage(a)
        self._size = (a.shape[1], a.shape[0])
        self.frames_painted += 1
        self._clamp_center()

    def paintEvent(self, event) -> None:  # noqa: N802 - Qt API
        self._take_pending()
        p = QPainter(self)
        p.fillRect(self.rect(), QColor("#15181c"))
        g = self._geometry()
        if self._qimg is None or g is None:
            p.setPen(QColor("#8a949e"))
            f = QFont(self.font())
            f.setPointSizeF(max(11.0, f.pointSizeF() * 1.3))
            p.setFont(f)
            p.drawText(self.rect(), Qt.AlignmentFlag.AlignCenter, self.placeholder)
            p.end()
            return
        s, ox, oy = g
        w, h = self._size
        target = QRectF(ox, oy, w * s, h * s)
        if s < 1.0:
            # Area-average down to the displayed size (thin laser stripes stay visible); cached
            # so hover repaints and overlay changes do not resize again.
            tw, th = max(1, int(round(w * s))), max(1, int(round(h * s)))
            key = (self.frames_painted, tw, th)
            if self._small_key != key:
                self._small = np.ascontiguousarray(cv2.resize(self._array, (tw, th), interpolation=cv2.INTER_AREA))
                self._small_q = _qimage(self._small)
                self._small_key = key
            p.drawImage(target, self._small_q)
        else:
            p.drawImage(target, self._qimg)
        self._paint_overlays(p, s, ox, oy)
        self._paint_hover(p)
        p.end()

    def _paint_overlays(self, p: QPainter, s: float, ox: float, oy: float) -> None:
        p.setRenderHint(QPainter.RenderHint.Antialiasing, True)

        def to_screen(xy: np.ndarray) -> np.ndarray:
            a = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
            return np.column_stack([ox + (a[:, 0] + 0.5) * s, oy + (a[:, 1] + 0.5) * s])

        for ov in self._overlays:
            if isinstance(ov, Points):
                xy = to_screen(ov.xy)
                xy = xy[np.isfinite(xy).all(axis=1)]
                pen = QPen(QColor(ov.color), max(1.0, float(ov.size)))
                pen.setCapStyle(Qt.PenCapStyle.RoundCap)
                p.setPen(pen)
                p.drawPoints(_polygon(xy))
            elif isinstance(ov, Polyline):
                xy = to_screen(ov.xy)
                pen = QPen(QColor(ov.color), max(0.5, float(ov.width)))
                pen.setJoinStyle(Qt.PenJoinStyle.RoundJoin)
                if ov.dashed:
                    pen.setStyle(Qt.PenStyle.DashLine)
                p.setPen(pen)
                # NaN rows split the line into separate pieces
                finite = np.isfinite(xy).all(axis=1)
                if finite.all():
                    poly = _polygon(xy)
                    p.drawPolygon(poly) if ov.closed else p.drawPolyline(poly)
                else:
                    idx = np.flatnonzero(finite)
                    for run in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1):
                        if len(run) > 1:
                            p.drawPolyline(_polygon(xy[run]))
            elif isinstance(ov, Rect):
                p.setPen(QPen(QColor(ov.color), max(0.5, float(ov.width))))
                p.setBrush(Qt.BrushStyle.NoBrush)
                p.drawRect(QRectF(ox + (ov.x + 0.5) * s, oy + (ov.y + 0.5) * s, ov.w * s, ov.h * s))
            elif isinstance(ov, Text):
                f = QFont(self.font())
                f.setPointSizeF(float(ov.size))
                f.setBold(True)
                p.setFont(f)
                pos = QPointF(ox + (ov.x + 0.5) * s, oy + (ov.y + 0.5) * s)
                rect = p.fontMetrics().boundingRect(ov.text)
                box = QRectF(pos.x(), pos.y(), rect.width() + 8, rect.height() + 4)
                p.fillRect(box, QColor(0, 0, 0, 150))
                p.setPen(QColor(ov.color))
                p.drawText(box, Qt.AlignmentFlag.AlignCenter, ov.text)
        p.setRenderHint(QPainter.RenderHint.Antialiasing, False)

    def _paint_hover(self, p: QPainter) -> None:
        if self._hover is None or self._array is None:
            return
        u, v = self._hover
        ui, vi = int(round(u)), int(round(v))
        h, w = self._array.shape[:2]
        if not (0 <= ui < w and 0 <= vi < h):
            return
        value = self._array[vi, ui]
        val = f"{int(value)}" if np.ndim(value) == 0 else "B{} G{} R{}".format(*map(int, value))
        text = f"u {u:.1f}  v {v:.1f}  = {val}   zoom x{self._zoom:.1f}"
        fm = p.fontMetrics()
        box = QRectF(4, self.height() - fm.height() - 8, fm.horizontalAdvance(text) + 12, fm.height() + 4)
        p.fillRect(box, QColor(0, 0, 0, 170))
        p.setPen(QColor("#e0e6ea"))
        p.drawText(box, Qt.AlignmentFlag.AlignCenter, text)

    # ------------------------------------------------------------------ mouse
    def wheelEvent(self, event) -> None:  # noqa: N802
        if self.image_size() is None:
            return
        steps = event.angleDelta().y() / 120.0
        if steps == 0:
            return
        anchor = self.map_to_image(event.position())
        self.set_zoom(self._zoom * (1.25 ** steps), anchor)
        event.accept()

    def mousePressEvent(self, event) -> None:  # noqa: N802
        if event.button() in (Qt.MouseButton.LeftButton, Qt.MouseButton.MiddleButton):
            self._press = event.position()
            size = self.image_size()
            if size is not None:
                self._press_center = self._center or (size[0] / 2, size[1] / 2)
            self._dragging = False
            event.accept()

    def mouseMoveEvent(self, event) -> None:  # noqa: N802
        pos = event.position()
        self._hover = self.map_to_image(pos)
        if self._press is not None and self._press_center is not None:
            d = pos - self._press
            if abs(d.x()) + abs(d.y()) >= 4:
                self._dragging = True
            if self._dragging and self._zoom > 1.0:
                g = self._geometry()
                if g is not None:
                    s = g[0]
                    self._center = (self._press_center[0] - d.x() / s, self._press_center[1] - d.y() / s)
                    self._clamp_center()
        self.update()

    def mouseReleaseEvent(self, event) -> None:  # noqa: N802
        if self._press is not None and not self._dragging and event.button() == Qt.MouseButton.LeftButton:
            uv = self.map_to_image(event.position())
            if uv is not None:
                size = self.image_size()
                if size and -0.5 <= uv[0] <= size[0] - 0.5 and -0.5 <= uv[1] <= size[1] - 0.5:
                    self.clicked.emit(float(uv[0]), float(uv[1]))
        self._press, self._press_center, self._dragging = None, None, False

    def mouseDoubleClickEvent(self, event) -> None:  # noqa: N802
        self.reset_view()

    def leaveEvent(self, event) -> None:  # noqa: N802
        self._hover = None
        self.update()

    def resizeEvent(self, event) -> None:  # noqa: N802
        self._clamp_center()
        super().resizeEvent(event)
