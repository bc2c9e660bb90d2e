"""The Calibrate workspace: a wizard frame with the step list on the left and the page on the right.

Steps come from ``app.registry.calibration_steps()`` (modules ``app/calibrate/steps/*.py``).
Each list entry shows the step's state from ``context.step_state(step.key, step.depends_on)``:
not done (grey), done (green) or stale (amber: a calibration it depends on is newer or
missing), refreshed on ``context.calibration_changed``. A page is built by ``step.factory(context)``
the first time it is shown; a factory that fails shows its error instead of breaking the window.
With no step installed the page area says so.
"""
from __future__ import annotations

import logging
import traceback
from typing import Any

from PySide6.QtCore import QSize, Qt, Signal
from PySide6.QtGui import QColor, QIcon, QPainter, QPixmap
from PySide6.QtWidgets import (QFrame, QHBoxLayout, QLabel, QListWidget, QListWidgetItem, QPushButton,
                               QStackedWidget, QVBoxLayout, QWidget)

from app import registry

log = logging.getLogger(__name__)

STATE_COLOURS = {"not done": "#5c6670", "done": "#2e9d4f", "stale": "#d49a00"}
STATE_TEXT = {"not done": "Not done", "done": "Done", "stale": "Stale \u2013 redo"}


def state_icon(state: str, size: int = 22) -> QIcon:
    """A filled circle in the state's colour (with a tick for done, ! for stale)."""
    pm = QPixmap(size, size)
    pm.fill(Qt.GlobalColor.transparent)
    p = QPainter(pm)
    p.setRenderHint(QPainter.RenderHint.Antialiasing)
    p.setBrush(QColor(STATE_COLOURS.get(state, "#5c6670")))
    p.setPen(Qt.PenStyle.NoPen)
    p.drawEllipse(1, 1, size - 2, size - 2)
    p.setPen(QColor("white"))
    f = p.font()
    f.setBold(True)
    f.setPixelSize(int(size * 0.62))
    p.setFont(f)
    mark = {"done": "\u2713", "stale": "!", "not done": ""}.get(state, "")
    if mark:
        p.drawText(pm.rect(), Qt.AlignmentFlag.AlignCenter, mark)
    p.end()
    return QIcon(pm)


def _placeholder(text: str, detail: str = "") -> QWidget:
    w = QWidget()
    lay = QVBoxLayout(w)
    lay.addStretch(1)
    t = QLabel(text)
    t.setObjectName("placeholderText")
    t.setAlignment(Qt.AlignmentFlag.AlignCenter)
    t.setWordWrap(True)
    lay.addWidget(t)
    if detail:
        d = QLabel(detail)
        d.setObjectName("pageSubtitle")
        d.setAlignment(Qt.AlignmentFlag.AlignCenter)
        d.setWordWrap(True)
        d.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        lay.addWidget(d)
    lay.addStretch(2)
    return w


class CalibrationWizard(QWidget):
    """Step list + lazily built pages; ``select_step(key)`` shows one."""

    step_selected = Signal(str)

    def __init__(self, context: Any, parent: QWidget | None = None,
                 steps: list[registry.CalibrationStep] | None = None) -> None:
        super().__init__(parent)
        self.context = context
        self.load_errors: list[str] = []
        if steps is None:
            try:
                steps = registry.calibration_steps()
            except Exception as exc:  # noqa: BLE001 - a broken step module must not kill the window
                log.exception("loading calibration steps")
                self.load_errors.append(f"{type(exc).__name__}: {exc}")
                steps = []
        self.steps = list(steps)
        self._pages: dict[str, QWidget] = {}

        root = QHBoxLayout(self)
        root.setContentsMargins(0, 0, 0, 0)
        root.setSpacing(0)

        left = QFrame()
        left.setObjectName("stepPane")
        ll = QVBoxLayout(left)
        ll.setContentsMargins(0, 0, 0, 0)
        ll.setSpacing(0)
        head = QLabel("  Calibration steps")
        head.setObjectName("panelTitle")
        head.setMinimumHeight(40)
        ll.addWidget(head)
        self.step_list = QListWidget()
        self.step_list.setObjectName("stepList")
        self.step_list.setIconSize(QSize(22, 22))
        self.step_list.setMinimumWidth(270)
        self.step_list.setMaximumWidth(340)
        ll.addWidget(self.step_list, 1)
        legend = QLabel("   ".join(f"<span style='color:{STATE_COLOURS[s]}'>\u25cf</span> {s.capitalize()}"
                                   for s in ("not done", "done", "stale")))
        legend.setObjectName("pageSubtitle")
        legend.setContentsMargins(12, 8, 8, 10)
        ll.addWidget(legend)
        root.addWidget(left)

        right = QWidget()
        rl = QVBoxLayout(right)
        rl.setContentsMargins(18, 12, 18, 12)
        rl.setSpacing(8)
        header = QHBoxLayout()
        titles = QVBoxLayout()
        self.title = QLabel("Calibration")
        self.title.setObjectName("pageTitle")
        self.subtitle = QLabel("")
        self.subtitle.setObjectName("pageSubtitle")
        self.subtitle.setWordWrap(True)
        titles.addWidget(self.title)
        titles.addWidget(self.subtitle)
        header.addLayout(titles, 1)
        self.badge = QLabel("")
        self.badge.setObjectName("stateBadge")
        header.addWidget(self.badge, 0, Qt.AlignmentFlag.AlignTop)
        rl.addLayout(header)
        self.pages = QStackedWidget()
        rl.addWidget(self.pages, 1)
        nav = QHBoxLayout()
        self.back_button = QPushButton("\u25c0  Back")
        self.next_button = QPushButton("Next step  \u25b6")
        self.next_button.setObjectName("primaryButton")
        self.back_button.clicked.connect(lambda: self._move(-1))
        self.next_button.clicked.connect(lambda: self._move(+1))
        nav.addWidget(self.back_button)
        nav.addStretch(1)
        nav.addWidget(self.next_button)
        rl.addLayout(nav)
        root.addWidget(right, 1)

        self._empty = _placeholder(
            "No calibration steps are installed yet.",
            "Camera, light-plane, hand-eye and preset-stereo steps appear here as they are added "
            "(modules in app/calibrate/steps/)."
            + ("\n\nSome step modules failed to load: " + "; ".join(self.load_errors) if self.load_errors else ""))
        self.pages.addWidget(self._empty)

        for step in self.steps:
            item = QListWidgetItem(step.title)
            item.setData(Qt.ItemDataRole.UserRole, step.key)
            item.setSizeHint(QSize(260, 58))
            self.step_list.addItem(item)
        self.step_list.currentRowChanged.connect(self._on_row)
        context.calibration_changed.connect(self.refresh_states)
        self.refresh_states()
        if self.steps:
            self.step_list.setCurrentRow(0)
        else:
            self.back_button.setEnabled(False)
            self.next_button.setEnabled(False)
            self.badge.hide()

    # ---------------------------------------------------------------- states
    def state_of(self, step: registry.CalibrationStep) -> str:
        try:
            return self.context.step_state(step.key, tuple(step.depends_on))
        except Exception:  # noqa: BLE001 - a damaged settings entry reads as not done
            log.exception("step_state(%s)", step.key)
            return "not done"

    def states(self) -> dict[str, str]:
        """Step key -> "not done" / "done" / "stale" as shown."""
        return {s.key: self.state_of(s) for s in self.steps}

    def refresh_states(self, *_: Any) -> None:
        for row, step in enumerate(self.steps):
            st = self.state_of(step)
            item = self.step_list.item(row)
            item.setIcon(state_icon(st))
            item.setText(f"{step.title}\n{STATE_TEXT.get(st, st)}")
            item.setData(Qt.ItemDataRole.UserRole + 1, st)
            tip = step.description or step.title
            if step.depends_on:
                tip += "\nNeeds: " + ", ".join(step.depends_on)
            item.setToolTip(tip)
        self._update_header()

    def _update_header(self) -> None:
        row = self.step_list.currentRow()
        if not (0 <= row < len(self.steps)):
            self.title.setText("Calibration")
            self.subtitle.setText("Work through the steps from top to bottom. Each saves a calibration file.")
            return
        step = self.steps[row]
        st = self.state_of(step)
        self.title.setText(f"{row + 1}. {step.title}")
        sub = step.description or ""
        if step.depends_on:
            sub = (sub + "  " if sub else "") + "Needs: " + ", ".join(step.depends_on) + "."
        self.subtitle.setText(sub)
        self.badge.setText(STATE_TEXT.get(st, st))
        self.badge.setStyleSheet(f"background: {STATE_COLOURS.get(st, '#5c6670')};")
        self.badge.show()
        self.back_button.setEnabled(row > 0)
        self.next_button.setEnabled(row < len(self.steps) - 1)

    # ---------------------------------------------------------------- pages
    def _page(self, step: registry.CalibrationStep) -> QWidget:
        page = self._pages.get(step.key)
        if page is None:
            try:
                page = step.factory(self.context)
                if not isinstance(page, QWidget):
                    raise TypeError(f"factory returned {type(page).__name__}, not a QWidget")
            except Exception as exc:  # noqa: BLE001
                log.error("building step %s: %s", step.key, traceback.format_exc())
                page = _placeholder(f"The page '{step.title}' could not be opened.", f"{type(exc).__name__}: {exc}")
            self._pages[step.key] = page
            self.pages.addWidget(page)
        return page

    def _on_row(self, row: int) -> None:
        if 0 <= row < len(self.steps):
            step = self.steps[row]
            self.pages.setCurrentWidget(self._page(step))
            self._update_header()
            self.step_selected.emit(step.key)

    def _move(self, delta: int) -> None:
        row = self.step_list.currentRow() + delta
        if 0 <= row < len(self.steps):
            self.step_list.setCurrentRow(row)

    def select_step(self, key: str) -> bool:
        """Show step ``key``; False when no such step."""
        for row, s in enumerate(self.steps):
            if s.key == key:
                self.step_list.setCurrentRow(row)
                return True
        return False

    def current_step(self) -> str | None:
        row = self.step_list.currentRow()
        return self.steps[row].key if 0 <= row < len(self.steps) else None

    def built_pages(self) -> list[str]:
        return list(self._pages)
