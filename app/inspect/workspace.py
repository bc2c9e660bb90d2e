"""The Inspect workspace: the inspect modes as sub-tabs.

Modes come from ``app.registry.inspect_modes()`` (modules ``app/inspect/modes/*.py``); the
default is "live" (``app/inspect/modes/live.py``, order 0). A mode's widget is built by
``mode.factory(context)`` when its tab is first shown; a factory that fails shows its error in
the tab. Modes receive frames by connecting to ``context.frame_arrived`` themselves; hidden
modes should skip heavy work (``widget.isVisible()``).
"""
from __future__ import annotations

import logging
import traceback
from typing import Any

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import QLabel, QTabWidget, QVBoxLayout, QWidget

from app import registry

log = logging.getLogger(__name__)


class _Lazy(QWidget):
    """Tab placeholder that builds the mode's widget on first show."""

    def __init__(self, mode: registry.InspectMode, context: Any) -> None:
        super().__init__()
        self.mode, self.context = mode, context
        self.inner: QWidget | None = None
        self._lay = QVBoxLayout(self)
        self._lay.setContentsMargins(0, 0, 0, 0)

    def build(self) -> QWidget:
        if self.inner is None:
            try:
                w = self.mode.factory(self.context)
                if not isinstance(w, QWidget):
                    raise TypeError(f"factory returned {type(w).__name__}, not a QWidget")
            except Exception as exc:  # noqa: BLE001 - one broken mode must not break the window
                log.error("building inspect mode %s: %s", self.mode.key, traceback.format_exc())
                w = QLabel(f"The mode '{self.mode.title}' could not be opened.\n\n{type(exc).__name__}: {exc}")
                w.setObjectName("placeholderText")
                w.setAlignment(Qt.AlignmentFlag.AlignCenter)
                w.setWordWrap(True)
            self.inner = w
            self._lay.addWidget(w)
        return self.inner


class InspectWorkspace(QWidget):
    mode_changed = Signal(str)

    def __init__(self, context: Any, parent: QWidget | None = None,
                 modes: list[registry.InspectMode] | None = None) -> None:
        super().__init__(parent)
        self.context = context
        if modes is None:
            try:
                modes = registry.inspect_modes()
            except Exception as exc:  # noqa: BLE001
                log.exception("loading inspect modes")
                modes = []
                self.load_error = f"{type(exc).__name__}: {exc}"
        self.modes = list(modes)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        self.tabs = QTabWidget()
        self.tabs.setObjectName("inspectTabs")
        self.tabs.setDocumentMode(True)
        lay.addWidget(self.tabs)
        self._lazy: list[_Lazy] = []
        for m in self.modes:
            holder = _Lazy(m, context)
            self._lazy.append(holder)
            self.tabs.addTab(holder, m.title)
            if m.description:
                self.tabs.setTabToolTip(self.tabs.count() - 1, m.description)
        if not self.modes:
            empty = QLabel("No inspect modes are installed.")
            empty.setObjectName("placeholderText")
            empty.setAlignment(Qt.AlignmentFlag.AlignCenter)
            self.tabs.addTab(empty, "Inspect")
        self.tabs.currentChanged.connect(self._on_tab)
        if self._lazy:
            self._on_tab(0)

    def _on_tab(self, index: int) -> None:
        if 0 <= index < len(self._lazy):
            self._lazy[index].build()
            self.mode_changed.emit(self.modes[index].key)

    def select_mode(self, key: str) -> bool:
        for i, m in enumerate(self.modes):
            if m.key == key:
                self.tabs.setCurrentIndex(i)
                self._lazy[i].build()
                return True
        return False

    def current_mode(self) -> str | None:
        i = self.tabs.currentIndex()
        return self.modes[i].key if 0 <= i < len(self.modes) else None

    def mode_widget(self, key: str) -> QWidget | None:
        """The built widget of mode ``key`` (None when not built yet or unknown)."""
        for holder in self._lazy:
            if holder.mode.key == key:
                return holder.inner
        return None
