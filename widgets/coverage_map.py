"""CoverageMapWidget: where the board has been seen across the image, and which tilts are covered.

    w = CoverageMapWidget()
    w.set_coverage(counts, image_size, tilt_bins={"left": True, ...}, tilts=[(tx, ty), ...])

Left: the image area (kept at the image's aspect ratio) as a grid of cells shaded by how many
views covered them (grey = none, then light to deep green), with the current board outline
drawn on top (``set_live_outline``). Right: a tilt compass; each of the four directions lights
up when a view was tilted >= 15 deg that way ("left" = left edge farther away), and every view
is a dot at (tilt_x, tilt_y). Pure QPainter; knows nothing about where the data comes from.
"""
from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPointF, QRectF, QSize, Qt
from PySide6.QtGui import QBrush, QColor, QFont, QPainter, QPen, QPolygonF
from PySide6.QtWidgets import QSizePolicy, QWidget

EMPTY = QColor("#3a3a3a")
GRID = QColor("#555555")


def _cell_colour(n: int, n_max: int) -> QColor:
    if n <= 0:
        return EMPTY
    t = min(1.0, n / max(3, n_max))
    return QColor(int(120 - 90 * t), int(190 - 40 * t), int(110 - 70 * t))


class CoverageMapWidget(QWidget):
    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.counts = np.zeros((10, 12), int)
        self.image_size = (1280, 1024)
        self.tilt_bins = {"left": False, "right": False, "top": False, "bottom": False}
        self.tilts: list[tuple[float, float]] = []
        self.outline: np.ndarray | None = None
        self.setMinimumSize(260, 150)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Fixed)

    def sizeHint(self) -> QSize:  # noqa: N802 - Qt API
        return QSize(360, 150)

    def set_coverage(self, counts: np.ndarray, image_size: tuple[int, int], tilt_bins: dict | None = None,
                     tilts: list[tuple[float, float]] | None = None) -> None:
        """counts (rows, cols) of views per cell; tilts: (tilt_x_deg, tilt_y_deg) per view."""
        self.counts = np.asarray(counts, int)
        self.image_size = tuple(image_size)
        if tilt_bins is not None:
            self.tilt_bins = dict(tilt_bins)
        self.tilts = list(tilts or [])
        self.update()

    def set_live_outline(self, points_px: np.ndarray | None) -> None:
        """Outline (convex hull, image px) of the board in the current frame, or None."""
        self.outline = None if points_px is None or len(points_px) < 3 else np.asarray(points_px, float)
        self.update()

    # ------------------------------------------------------------------ paint
    def _map_rect(self) -> QRectF:
        h = self.height() - 8
        w_avail = self.width() - h - 24
        iw, ih = self.image_size
        scale = min(w_avail / iw, h / ih)
        return QRectF(4, 4 + (h - ih * scale) / 2, iw * scale, ih * scale)

    def paintEvent(self, event) -> None:  # noqa: N802 - Qt API
        p = QPainter(self)
        p.setRenderHint(QPainter.RenderHint.Antialiasing)
        p.fillRect(self.rect(), QColor("#202020"))
        r = self._map_rect()
        rows, cols = self.counts.shape
        cw, ch = r.width() / cols, r.height() / rows
        n_max = int(self.counts.max()) if self.counts.size else 0
        p.setPen(QPen(GRID, 1))
        for i in range(rows):
            for j in range(cols):
                p.setBrush(QBrush(_cell_colour(int(self.counts[i, j]), n_max)))
                p.drawRect(QRectF(r.x() + j * cw, r.y() + i * ch, cw, ch))
        if self.outline is not None:
            import cv2

            hull = cv2.convexHull(self.outline.astype(np.float32)).reshape(-1, 2)
            sx, sy = r.width() / self.image_size[0], r.height() / self.image_size[1]
            poly = QPolygonF([QPointF(r.x() + u * sx, r.y() + v * sy) for u, v in hull])
            p.setPen(QPen(QColor("#ffd54f"), 2))
            p.setBrush(Qt.BrushStyle.NoBrush)
            p.drawPolygon(poly)
        covered = float((self.counts > 0).mean()) if self.counts.size else 0.0
        p.setPen(QColor("#e0e0e0"))
        p.setFont(QFont(self.font().family(), 8))
        p.drawText(QRectF(r.x() + 3, r.y() + 2, r.width(), 14), f"image covered {covered:.0%}")
        self._paint_compass(p, QRectF(r.right() + 14, 4, self.height() - 8, self.height() - 8))
        p.end()

    def _paint_compass(self, p: QPainter, box: QRectF) -> None:
        c = box.center()
        rad = box.width() / 2 - 10
        p.setPen(QPen(GRID, 1))
        p.setBrush(Qt.BrushStyle.NoBrush)
        p.drawEllipse(c, rad, rad)
        p.drawEllipse(c, rad * 15 / 45, rad * 15 / 45)
        dirs = {"left": (-1, 0), "right": (1, 0), "top": (0, -1), "bottom": (0, 1)}
        for name, (dx, dy) in dirs.items():
            on = self.tilt_bins.get(name, False)
            col = QColor("#66bb6a") if on else QColor("#ef5350")
            tip = QPointF(c.x() + dx * rad, c.y() + dy * rad)
            base = QPointF(c.x() + dx * rad * 0.55, c.y() + dy * rad * 0.55)
            nx, ny = -dy * 6, dx * 6
            tri = QPolygonF([tip, QPointF(base.x() + nx, base.y() + ny), QPointF(base.x() - nx, base.y() - ny)])
            p.setPen(Qt.PenStyle.NoPen)
            p.setBrush(QBrush(col))
            p.drawPolygon(tri)
        # views: tilt_x > 0 = left edge away -> drawn to the left
        p.setBrush(QBrush(QColor("#ffffff")))
        for tx, ty in self.tilts:
            x = c.x() - np.clip(tx, -45, 45) / 45 * rad
            y = c.y() - np.clip(ty, -45, 45) / 45 * rad
            p.drawEllipse(QPointF(x, y), 2.5, 2.5)
        p.setPen(QColor("#bdbdbd"))
        p.setFont(QFont(self.font().family(), 7))
        p.drawText(QRectF(box.x(), box.bottom() - 10, box.width(), 10), Qt.AlignmentFlag.AlignCenter, "tilts")
