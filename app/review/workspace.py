"""The Review workspace: stored sessions, their details, replay in Inspect, offline review of scans.

Lists the recordings under ``<data_dir>/recordings``, the scan sessions under ``<data_dir>/scans``
and everything in the session catalog (``<data_dir>/catalog.sqlite``). Selecting a recording shows
its ``describe()`` information and first frame; "Replay in Inspect" makes it the active source
(``context.request_source("replay:DIR")``) and emits ``replay_requested`` so the main window
switches to Inspect. Selecting a scan session shows it in ``app.review.scan_view.ScanView``
(3-D view, height map, report, segment plot, re-analysis, export). "Import height map..." turns
an .npy/.csv/.x3p file into a new scan session. "Add to catalog..." indexes a recording or scan
folder stored elsewhere; "Remove from list" removes the catalog entry only (files are never
deleted here). Listing, describing, loading and analysing run in worker threads.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from PySide6.QtCore import QUrl, Qt, Signal
from PySide6.QtGui import QColor, QDesktopServices
from PySide6.QtWidgets import (QAbstractItemView, QFileDialog, QFrame, QHBoxLayout, QHeaderView, QInputDialog, QLabel,
                               QPushButton, QSplitter, QStackedWidget, QTableWidget, QTableWidgetItem, QTextBrowser, QVBoxLayout,
                               QWidget)

from app.review.sessions import SessionRow, list_sessions, session_details
from app.workers import run_task
from core.io.catalog import CATALOG_FILENAME, Catalog
from widgets.image_view import ImageView

log = logging.getLogger(__name__)

COLUMNS = ["Created", "Name", "Kind", "Frames", "Duration", "Source", "Summary", "Status"]
STATUS_COLOURS = {"indexed": "#2e9d4f", "on disk": "#aab4be", "not closed": "#d49a00", "missing": "#c8372d"}


def _fmt_created(s: str) -> str:
    return s.replace("T", "  ").split("+")[0] if s else ""


def _fmt_source(s: str) -> str:
    """Short source text for the list ("import: map.x3p", "replay: 2026..._sim"); the full one is the tooltip."""
    for prefix in ("import:", "replay:"):
        if s.startswith(prefix):
            return f"{prefix} {Path(s[len(prefix):]).name}"
    return s


def _import_needs_spacing(path: str) -> bool:
    """True when a height-map file does not carry its spacing (.npy without side .json, CSV without dx_mm)."""
    from core.io.heightmap_files import side_json_path

    p = Path(path)
    if p.suffix.lower() == ".npy":
        return not side_json_path(p).exists()
    if p.suffix.lower() == ".csv":
        try:
            with open(p, encoding="utf-8-sig", errors="replace") as fh:
                for _ in range(50):
                    line = fh.readline()
                    if not line:
                        break
                    if line.lstrip().startswith("#") and "dx_mm" in line.lower():
                        return False
        except OSError:
            return False
        return True
    return False


class ReviewWorkspace(QWidget):
    replay_requested = Signal(str)
    sessions_loaded = Signal(int)
    details_loaded = Signal(str)
    scan_imported = Signal(str)

    def __init__(self, context: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.context = context
        self.rows: list[SessionRow] = []
        self.details: dict[str, Any] | None = None
        self._detail_request = 0
        self._tasks: list[Any] = []
        self._select_after_refresh: str | None = None
        self._compact = False

        root = QVBoxLayout(self)
        root.setContentsMargins(0, 0, 0, 0)
        root.setSpacing(0)
        bar = QFrame()
        bar.setObjectName("modeBar")
        bl = QHBoxLayout(bar)
        bl.setContentsMargins(12, 8, 12, 8)
        title = QLabel("Stored sessions")
        title.setObjectName("pageTitle")
        bl.addWidget(title)
        self.count_label = QLabel("")
        self.count_label.setObjectName("pageSubtitle")
        self.count_label.setMinimumWidth(self.count_label.fontMetrics().horizontalAdvance("0000 sessions") + 12)
        bl.addWidget(self.count_label)
        bl.addStretch(1)
        self.refresh_button = QPushButton("\u21bb  Refresh")
        self.import_button = QPushButton("Import height map\u2026")
        self.import_button.setToolTip("Turn a height map (.npy, .csv, .x3p) into a scan session: analysed, graded, "
                                      "stored under the data folder's scans/ and indexed")
        self.add_button = QPushButton("Add to catalog\u2026")
        self.remove_button = QPushButton("Remove from list")
        self.open_button = QPushButton("Open folder")
        self.replay_button = QPushButton("\u25b6  Replay in Inspect")
        self.replay_button.setObjectName("primaryButton")
        self.remove_button.setToolTip("Removes the catalog entry only; the files stay on disk")
        for b in (self.refresh_button, self.import_button, self.add_button, self.remove_button, self.open_button,
                  self.replay_button):
            bl.addWidget(b)
        self.refresh_button.clicked.connect(self.refresh)
        self.import_button.clicked.connect(self._ask_import)
        self.add_button.clicked.connect(self._ask_add)
        self.remove_button.clicked.connect(self.remove_selected)
        self.open_button.clicked.connect(self._open_folder)
        self.replay_button.clicked.connect(self.replay_selected)
        root.addWidget(bar)

        split = QSplitter(Qt.Orientation.Horizontal)
        self.list_stack = QStackedWidget()
        self.table = QTableWidget(0, len(COLUMNS))
        self.table.setHorizontalHeaderLabels(COLUMNS)
        self.table.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        self.table.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.setAlternatingRowColors(True)
        self.table.verticalHeader().setVisible(False)
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        self.table.horizontalHeader().setSectionResizeMode(1, QHeaderView.ResizeMode.Stretch)
        self.table.itemSelectionChanged.connect(self._on_selection)
        self.table.itemDoubleClicked.connect(lambda *_: self.replay_selected())
        self.empty_label = QLabel("No stored sessions yet.\n\nRecord one in Inspect (\u25cf Record), import a height "
                                  "map with \u201cImport height map\u2026\u201d, or add a folder with "
                                  "\u201cAdd to catalog\u2026\u201d.")
        self.empty_label.setObjectName("placeholderText")
        self.empty_label.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.empty_label.setWordWrap(True)
        self.list_stack.addWidget(self.table)
        self.list_stack.addWidget(self.empty_label)
        split.addWidget(self.list_stack)

        right = QWidget()
        rl = QVBoxLayout(right)
        rl.setContentsMargins(10, 10, 10, 10)
        self.detail_title = QLabel("Select a session")
        self.detail_title.setObjectName("panelTitle")
        self.detail_title.setWordWrap(True)
        rl.addWidget(self.detail_title)
        self.thumb = ImageView(placeholder="No session selected")
        self.thumb.setMinimumHeight(220)
        rl.addWidget(self.thumb, 3)
        self.info = QTextBrowser()
        self.info.setOpenLinks(False)
        rl.addWidget(self.info, 2)
        self.detail_stack = QStackedWidget()
        self.detail_stack.addWidget(right)
        self.recording_panel = right
        self.scan_view = None          # app.review.scan_view.ScanView, built when a scan is first selected
        split.addWidget(self.detail_stack)
        split.setStretchFactor(0, 3)
        split.setStretchFactor(1, 2)
        split.setSizes([820, 560])
        self.split = split
        root.addWidget(split, 1)

        runner = getattr(context, "source_runner", None)
        if runner is not None:
            runner.recording_finished.connect(lambda *_: self.refresh())
        self._update_buttons()
        self.refresh()

    def showEvent(self, event) -> None:  # noqa: N802 - Qt API
        """Coming back to Review lists what was saved meanwhile (e.g. a scan saved in Inspect)."""
        super().showEvent(event)
        if getattr(self, "_shown_once", False):
            self.refresh()
        self._shown_once = True

    # ---------------------------------------------------------------- paths
    @property
    def recordings_dir(self) -> Path:
        return Path(self.context.data_dir) / "recordings"

    @property
    def catalog_path(self) -> Path:
        return Path(self.context.data_dir) / CATALOG_FILENAME

    @property
    def scans_dir(self) -> Path:
        return Path(self.context.data_dir) / "scans"

    # ---------------------------------------------------------------- list
    def refresh(self) -> None:
        """Reload the session list (worker thread)."""
        self.count_label.setText("loading\u2026")
        t = run_task(self, list_sessions, self.recordings_dir, self.catalog_path, self.scans_dir,
                     on_done=self._on_sessions, on_error=self._on_error)
        self._tasks = [x for x in self._tasks if x.running] + [t]

    def _on_sessions(self, rows: list[SessionRow]) -> None:
        selected = self.selected_path()
        self.rows = list(rows)
        self.table.setRowCount(len(self.rows))
        for r, s in enumerate(self.rows):
            dur = f"{s.duration_s:.1f} s" if s.duration_s is not None else ""
            vals = [_fmt_created(s.created), s.name, s.kind, "" if s.frames is None else str(s.frames), dur,
                    _fmt_source(s.source), self._summary_cell(s), s.status]
            for c, v in enumerate(vals):
                item = QTableWidgetItem(v)
                item.setToolTip(s.path if c != 5 else f"{s.source}\n{s.path}")
                if c == len(vals) - 1:
                    item.setForeground(QColor(STATUS_COLOURS.get(s.status, "#aab4be")))
                self.table.setItem(r, c, item)
        n = len(self.rows)
        self.count_label.setText(f"{n} session{'s' if n != 1 else ''}")
        self.count_label.setToolTip(f"Recordings folder: {self.recordings_dir}\nScans folder: {self.scans_dir}\n"
                                    f"Catalog: {self.catalog_path}")
        self.list_stack.setCurrentWidget(self.table if n else self.empty_label)
        target = getattr(self, "_select_after_refresh", None)
        self._select_after_refresh = None
        if target and self.select_path(target):
            pass
        elif selected:
            self.select_path(selected)
        elif n:
            self.table.selectRow(0)
        self._update_buttons()
        self.sessions_loaded.emit(n)

    def _on_error(self, exc: BaseException, tb: str) -> None:
        log.info("review: %s", tb)
        self.count_label.setText("")
        self.context.source_error.emit(str(exc))

    def selected_row(self) -> SessionRow | None:
        rows = self.table.selectionModel().selectedRows() if self.table.selectionModel() else []
        if not rows:
            return None
        i = rows[0].row()
        return self.rows[i] if 0 <= i < len(self.rows) else None

    def selected_path(self) -> str | None:
        r = self.selected_row()
        return r.path if r else None

    def select_path(self, path: str) -> bool:
        p = str(Path(path).resolve())
        for i, r in enumerate(self.rows):
            if r.path == p:
                self.table.selectRow(i)
                return True
        return False

    def _update_buttons(self) -> None:
        r = self.selected_row()
        self.replay_button.setEnabled(bool(r and r.exists and r.kind == "recording"))
        self.open_button.setEnabled(bool(r and r.exists))
        self.remove_button.setEnabled(bool(r and r.indexed))

    # ---------------------------------------------------------------- details
    def _on_selection(self) -> None:
        self._update_buttons()
        r = self.selected_row()
        self._detail_request += 1
        if r is None:
            return
        self.detail_title.setText(r.name)
        if r.exists and self._is_scan_folder(r):
            self._show_scan(r)
            return
        self._show_recording_panel()
        if not r.exists:
            self.thumb.clear()
            self.info.setHtml(f"<p style='color:#ff8a80'><b>Missing:</b> {r.path} is no longer on disk. "
                              "Remove it from the list, or restore the folder.</p>")
            return
        if r.kind != "recording":
            self.thumb.clear()
            self.info.setHtml(self._summary_html(r.summary, r.path))
            return
        self.info.setHtml("<p>Reading the recording\u2026</p>")
        req = self._detail_request
        t = run_task(self, session_details, r.path,
                     on_done=lambda info, req=req: self._on_details(req, info),
                     on_error=lambda exc, tb, req=req: self._on_details_error(req, exc))
        self._tasks = [x for x in self._tasks if x.running] + [t]

    # ---------------------------------------------------------------- scans
    @staticmethod
    def _is_scan_folder(r: SessionRow) -> bool:
        return r.kind == "scan" and Path(r.path).is_dir()

    def _ensure_scan_view(self):
        if self.scan_view is None:
            from app.review.scan_view import ScanView

            self.scan_view = ScanView(self.context)
            self.detail_stack.addWidget(self.scan_view)
        return self.scan_view

    def _show_scan(self, r: SessionRow) -> None:
        view = self._ensure_scan_view()
        if self.detail_stack.currentWidget() is not view:
            self.detail_stack.setCurrentWidget(view)
            self._set_compact_list(True)
        if view.folder != r.path or view.data is None:
            view.open(r.path)

    def _show_recording_panel(self) -> None:
        if self.detail_stack.currentWidget() is not self.recording_panel:
            self.detail_stack.setCurrentWidget(self.recording_panel)
            self._set_compact_list(False)

    def _summary_cell(self, s: SessionRow) -> str:
        """The Summary column: a scan's one line; in the compact list (Kind, Frames, Duration hidden)
        recordings say what they are there."""
        if s.summary_text or not self._compact or s.kind != "recording":
            return s.summary_text
        bits = ["recording"]
        if s.frames is not None:
            bits.append(f"{s.frames} frames")
        if s.duration_s is not None:
            bits.append(f"{s.duration_s:.1f} s")
        return ", ".join(bits)

    def _set_compact_list(self, compact: bool) -> None:
        """A scan needs the room: the list keeps Name, Summary and Status (the rest is in the scan's
        caption and the tooltips) and ~36 % of the width."""
        self._compact = compact
        for name in ("Created", "Kind", "Frames", "Duration", "Source"):
            self.table.setColumnHidden(COLUMNS.index(name), compact)
        col = COLUMNS.index("Summary")
        for i, r in enumerate(self.rows):
            item = self.table.item(i, col)
            if item is not None:
                item.setText(self._summary_cell(r))
        total = max(sum(self.split.sizes()), 1000)
        left = int(total * (0.36 if compact else 0.6))
        self.split.setSizes([left, total - left])

    def import_heightmap(self, path: str | Path, spacing_mm: float | None = None, cutoff_mm: float = 0.8) -> None:
        """Import a height-map file as a new scan session under ``<data_dir>/scans`` (worker); the list
        then selects it and ``scan_imported`` is emitted with its folder."""
        from core.io.scan_session import import_heightmap_file, new_scan_folder

        folder = new_scan_folder(self.context.data_dir, Path(path).stem)
        self.count_label.setText(f"importing {Path(path).name}\u2026")
        t = run_task(self, import_heightmap_file, str(path), folder, spacing_mm, cutoff_mm, None, self.catalog_path,
                     on_done=self._on_imported, on_error=self._on_error)
        self._tasks = [x for x in self._tasks if x.running] + [t]

    def _on_imported(self, session: Any) -> None:
        folder = str(session.folder)
        self.context.status_message.emit(f"Imported as scan session {folder}: {session.summary}")
        self._select_after_refresh = folder
        self.refresh()
        self.scan_imported.emit(folder)

    def _ask_import(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Import a height map as a scan session", str(self.context.data_dir),
                                              "Height maps (*.npy *.csv *.x3p)")
        if not path:
            return
        spacing = None
        if _import_needs_spacing(path):
            spacing, ok = QInputDialog.getDouble(
                self, "Point spacing", f"{Path(path).name} does not say its point spacing.\n"
                "Distance between neighbouring points (mm):", 0.05, 0.0001, 100.0, 4)
            if not ok:
                return
        self.import_heightmap(path, spacing)

    def _on_details(self, req: int, info: dict[str, Any]) -> None:
        if req != self._detail_request:
            return  # the user selected another session meanwhile
        self.details = info
        thumb = info.get("thumbnail")
        self.thumb.set_image(thumb) if thumb is not None else self.thumb.clear()
        self.info.setHtml(self._summary_html({k: v for k, v in info.items() if k != "thumbnail"}, info.get("folder", "")))
        self.details_loaded.emit(str(info.get("folder", "")))

    def _on_details_error(self, req: int, exc: BaseException) -> None:
        if req != self._detail_request:
            return
        self.details = None
        self.thumb.clear()
        self.info.setHtml(f"<p style='color:#ff8a80'><b>Cannot read this session:</b> {exc}</p>")

    @staticmethod
    def _summary_html(info: dict[str, Any], path: str) -> str:
        rows = []
        warnings = info.get("warnings") or []
        order = ["source", "created", "frames", "fps", "duration_s", "image", "stereo", "closed", "event_streams",
                 "format", "schema_version", "settings"]
        keys = [k for k in order if k in info] + [k for k in info if k not in order and k not in ("warnings", "folder")]
        for k in keys:
            v = info[k]
            if isinstance(v, dict):
                v = ", ".join(f"{a}: {b}" for a, b in v.items()) if v else "\u2014"
            elif isinstance(v, list):
                v = ", ".join(map(str, v)) if v else "\u2014"
            elif v is None:
                v = "\u2014"
            rows.append(f"<tr><td style='color:#9aa5b0;padding-right:14px'>{k.replace('_', ' ')}</td>"
                        f"<td><b>{v}</b></td></tr>")
        html = ""
        if warnings:
            html += "".join(f"<p style='color:#ffcc66'><b>\u26a0 {w}</b></p>" for w in warnings)
        html += f"<table>{''.join(rows)}</table><p style='color:#9aa5b0'>{path}</p>"
        return html

    # ---------------------------------------------------------------- actions
    def replay_selected(self) -> None:
        r = self.selected_row()
        if r is None or not r.exists or r.kind != "recording":
            return
        self.context.request_source(f"replay:{r.path}")
        self.replay_requested.emit(r.path)

    def add_folder(self, folder: str | Path) -> int:
        """Index recording or scan ``folder`` in the catalog (GUI thread: reads the manifest only)."""
        from core.errors import InputError

        folder = Path(folder)
        m = folder / "manifest.json"
        if not m.exists():
            raise InputError(f"{folder} is not a Weldscope recording (no manifest.json). Choose a recording folder.")
        try:
            manifest = json.loads(m.read_text(encoding="utf-8"))
        except ValueError as exc:
            raise InputError(f"{m} is damaged ({exc}).") from exc
        from core.io.scan_session import FORMAT as SCAN_FORMAT

        if isinstance(manifest, dict) and manifest.get("format") == SCAN_FORMAT:
            sid = Catalog(self.catalog_path).add(
                "scan", folder, created=manifest.get("created"),
                summary={"format": SCAN_FORMAT, "text": manifest.get("summary"), "source": manifest.get("source"),
                         "frame": manifest.get("frame"), "points": (manifest.get("counts") or {}).get("points")})
            self._select_after_refresh = str(folder.resolve())
            self.refresh()
            return sid
        sid = Catalog(self.catalog_path).add(
            "recording", folder, created=manifest.get("created"),
            summary={"source": manifest.get("source"), "frames": manifest.get("frame_count"),
                     "image": manifest.get("image")})
        self.refresh()
        return sid

    def _ask_add(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Choose a recording or scan folder to add to the catalog")
        if folder:
            from core.errors import WeldscopeError

            try:
                self.add_folder(folder)
            except WeldscopeError as exc:
                self.context.source_error.emit(str(exc))

    def remove_selected(self) -> None:
        r = self.selected_row()
        if r is None or not r.indexed:
            return
        Catalog(self.catalog_path).remove(r.path)
        self.context.status_message.emit(f"Removed {r.name} from the catalog (files kept).")
        self.refresh()

    def _open_folder(self) -> None:
        r = self.selected_row()
        if r is not None and r.exists:
            QDesktopServices.openUrl(QUrl.fromLocalFile(r.path))
