"""FiguresPanel: a side panel of named figures (label, large value, unit), grouped.

    panel = FiguresPanel()
    panel.set_figure("Frame", 123)
    panel.set_figure("Latency", 12.3, "ms", precision=1)
    panel.set_figures({"Sa": 1.23, "Sq": 1.5}, group="Surface", unit="um")
    panel.remove_group("Surface")

Values are shown with a fixed number of decimals so they do not jump around; NaN / None
shows an em dash. Pure Qt widgets; knows nothing about where the numbers come from.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QFrame, QGridLayout, QLabel, QScrollArea, QVBoxLayout, QWidget


def format_value(value: Any, precision: int | None = None) -> str:
    """Text for a figure: ints as is, floats with ``precision`` decimals (default: 3
    significant-ish), None/NaN as an em dash, anything else via str()."""
    if value is None:
        return "\u2014"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return f"{value:d}"
    if isinstance(value, float):
        if not math.isfinite(value):
            return "\u2014"
        if precision is None:
            a = abs(value)
            precision = 0 if a >= 1000 else 1 if a >= 100 else 2 if a >= 1 else 3
        return f"{value:.{precision}f}"
    try:
        import numpy as np

        if isinstance(value, np.generic):
            return format_value(value.item(), precision)
    except ImportError:  # pragma: no cover
        pass
    return str(value)


class _Group(QFrame):
    def __init__(self, title: str, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("figureGroup")
        lay = QVBoxLayout(self)
        lay.setContentsMargins(10, 8, 10, 8)
        lay.setSpacing(4)
        self.title = QLabel(title)
        self.title.setObjectName("figureGroupTitle")
        lay.addWidget(self.title)
        self.grid = QGridLayout()
        self.grid.setHorizontalSpacing(8)
        self.grid.setVerticalSpacing(2)
        self.grid.setColumnStretch(1, 1)
        lay.addLayout(self.grid)
        self.rows: dict[str, tuple[QLabel, QLabel, QLabel]] = {}


class FiguresPanel(QScrollArea):
    """Named figures in groups; see the module docstring."""

    def __init__(self, parent: QWidget | None = None, title: str = "") -> None:
        super().__init__(parent)
        self.setObjectName("figuresPanel")
        self.setWidgetResizable(True)
        self.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.setMinimumWidth(240)
        body = QWidget()
        body.setObjectName("figuresBody")
        self._lay = QVBoxLayout(body)
        self._lay.setContentsMargins(6, 6, 6, 6)
        self._lay.setSpacing(8)
        if title:
            t = QLabel(title)
            t.setObjectName("panelTitle")
            self._lay.addWidget(t)
        self._lay.addStretch(1)
        self.setWidget(body)
        self._groups: dict[str, _Group] = {}

    def _group(self, name: str) -> _Group:
        g = self._groups.get(name)
        if g is None:
            g = _Group(name)
            self._lay.insertWidget(self._lay.count() - 1, g)
            self._groups[name] = g
        return g

    def set_figure(self, name: str, value: Any, unit: str = "", group: str = "Live",
                   precision: int | None = None, tooltip: str = "") -> None:
        """Show ``value`` under ``name`` in ``group`` (created on first use)."""
        g = self._group(group)
        row = g.rows.get(name)
        if row is None:
            n, v, u = QLabel(name), QLabel(), QLabel(unit)
            n.setObjectName("figureName")
            v.setObjectName("figureValue")
            u.setObjectName("figureUnit")
            v.setAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
            r = len(g.rows)
            g.grid.addWidget(n, r, 0)
            g.grid.addWidget(v, r, 1)
            g.grid.addWidget(u, r, 2)
            row = g.rows[name] = (n, v, u)
        row[1].setText(format_value(value, precision))
        if unit and row[2].text() != unit:
            row[2].setText(unit)
        if tooltip:
            row[0].setToolTip(tooltip)

    def set_figures(self, values: Mapping[str, Any], group: str = "Live", unit: str = "",
                    precision: int | None = None) -> None:
        for k, v in values.items():
            self.set_figure(k, v, unit, group, precision)

    def value_text(self, name: str, group: str = "Live") -> str | None:
        """The text shown for a figure (None when absent) - for tests and screenshots."""
        g = self._groups.get(group)
        row = g.rows.get(name) if g else None
        return row[1].text() if row else None

    def groups(self) -> list[str]:
        return list(self._groups)

    def remove_group(self, group: str) -> None:
        g = self._groups.pop(group, None)
        if g is not None:
            g.setParent(None)
            g.deleteLater()

    def clear(self) -> None:
        for name in list(self._groups):
            self.remove_group(name)
