"""SourceSelector: the toolbar combo box that chooses the frame source.

Entries: "Simulated cell" (``sim``), the other simulated scenes (``sim:NAME``), recent replay
folders (``replay:DIR``), "Replay folder..." (folder dialog), "Camera 0/1" (``camera:N``) and
"Camera URL..." (text dialog). Choosing one emits ``source_requested(spec)``; the widget does not
open anything itself. ``set_current(spec)`` shows the active source without emitting.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterable

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import QComboBox, QFileDialog, QInputDialog, QWidget

_ASK_FOLDER = "__ask_folder__"
_ASK_URL = "__ask_url__"


def describe_spec(spec: str) -> str:
    """Human text for a source spec ("sim" -> "Simulated cell")."""
    kind, _, arg = (spec or "").partition(":")
    if kind == "sim":
        return "Simulated cell" if arg in ("", "cell") else f"Simulated: {arg}"
    if kind == "replay":
        return f"Replay: {Path(arg).name or arg}"
    if kind == "camera":
        return f"Camera {arg}" if arg.isdigit() else f"Camera: {arg}"
    return spec


class SourceSelector(QComboBox):
    source_requested = Signal(str)

    def __init__(self, parent: QWidget | None = None, scenes: Iterable[str] = (),
                 recent_replays: Iterable[str] = (), cameras: Iterable[int] = (0, 1),
                 ask_folder: Callable[[QWidget], str] | None = None,
                 ask_url: Callable[[QWidget], str] | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("sourceSelector")
        self.setMinimumWidth(260)
        self.setToolTip("Frame source: the simulated cell, a recorded session, or a camera")
        self._ask_folder = ask_folder or self._dialog_folder
        self._ask_url = ask_url or self._dialog_url
        self._current = ""
        self._scenes = [s for s in scenes if s != "cell"]
        self._recent = [r for r in recent_replays if r]
        self._cameras = list(cameras)
        self._rebuild()
        self.activated.connect(self._on_activated)

    # ---------------------------------------------------------------- items
    def _rebuild(self) -> None:
        self.blockSignals(True)
        self.clear()
        self.addItem("Simulated cell", "sim")
        for s in self._scenes:
            self.addItem(describe_spec(f"sim:{s}"), f"sim:{s}")
        self.insertSeparator(self.count())
        for r in self._recent[:5]:
            self.addItem(describe_spec(f"replay:{r}"), f"replay:{r}")
            self.setItemData(self.count() - 1, r, Qt.ItemDataRole.ToolTipRole)
        self.addItem("Replay folder\u2026", _ASK_FOLDER)
        self.insertSeparator(self.count())
        for c in self._cameras:
            self.addItem(f"Camera {c}", f"camera:{c}")
        self.addItem("Camera URL\u2026", _ASK_URL)
        self.blockSignals(False)
        self._select(self._current)

    def specs(self) -> list[str]:
        """Source specs offered (dialog entries excluded)."""
        out = []
        for i in range(self.count()):
            d = self.itemData(i)
            if isinstance(d, str) and d and not d.startswith("__"):
                out.append(d)
        return out

    def add_recent_replay(self, folder: str) -> None:
        self._recent = [folder] + [r for r in self._recent if r != folder]
        self._rebuild()

    def recent_replays(self) -> list[str]:
        return list(self._recent)

    def _select(self, spec: str) -> None:
        if not spec:
            return
        norm = "sim" if spec in ("sim", "sim:cell") else spec
        idx = self.findData(norm)
        if idx < 0:
            # an ad-hoc source (e.g. a URL given on the command line): show it on top
            self.blockSignals(True)
            self.insertItem(0, describe_spec(norm), norm)
            self.blockSignals(False)
            idx = 0
        self.blockSignals(True)
        self.setCurrentIndex(idx)
        self.blockSignals(False)

    def set_current(self, spec: str) -> None:
        """Show ``spec`` as the active source (no signal)."""
        self._current = spec
        if spec.startswith("replay:") and spec[7:] not in self._recent:
            self._recent.insert(0, spec[7:])
            self._rebuild()
        else:
            self._select(spec)

    def current_spec(self) -> str:
        return self._current

    # ---------------------------------------------------------------- choosing
    def _on_activated(self, index: int) -> None:
        data = self.itemData(index)
        spec = ""
        if data == _ASK_FOLDER:
            folder = self._ask_folder(self)
            spec = f"replay:{folder}" if folder else ""
        elif data == _ASK_URL:
            url = self._ask_url(self)
            spec = f"camera:{url}" if url else ""
        elif isinstance(data, str):
            spec = data
        if not spec:
            self._select(self._current)     # dialog cancelled: back to the active source
            return
        self.set_current(spec)
        self.source_requested.emit(spec)

    @staticmethod
    def _dialog_folder(parent: QWidget) -> str:
        return QFileDialog.getExistingDirectory(parent, "Choose a recording folder to replay")

    @staticmethod
    def _dialog_url(parent: QWidget) -> str:
        text, ok = QInputDialog.getText(parent, "Camera stream",
                                        "Stream URL (e.g. rtsp://192.168.0.10/stream) or device path:")
        return text.strip() if ok else ""
