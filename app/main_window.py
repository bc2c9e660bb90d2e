"""The Weldscope main window: Calibrate / Inspect / Review workspaces, source selector, status bar.

    app = ensure_app()
    window = MainWindow(AppContext())
    window.show(); window.start_source("sim")
    app.exec()

Layout: a toolbar (title, source selector), a red banner for source errors (dismissable, never
modal so nothing blocks), a side bar switching the three workspaces, and the status bar
(source, source frame rate, processing latency, link state, recording). The window owns the
``SourceRunner`` (``context.source_runner``). Closing it saves the settings (geometry, last
source, workspace, recent replays) unless ``persist=False``, stops the source thread and every
``app.workers`` task with bounded waits, and finalises every 3-D view.
"""
from __future__ import annotations

import logging
import os
import sys

from PySide6.QtCore import QByteArray, Qt, QTimer, Signal
from PySide6.QtGui import QIcon
from PySide6.QtWidgets import (QApplication, QButtonGroup, QFrame, QHBoxLayout, QLabel, QMainWindow, QPushButton,
                               QSizePolicy, QStackedWidget, QToolBar, QToolButton, QVBoxLayout, QWidget)

import resources
from app.calibrate.wizard import CalibrationWizard
from app.context import AppContext
from app.inspect.workspace import InspectWorkspace
from app.review.workspace import ReviewWorkspace
from app.source_runner import SourceRunner
from app.workers import stop_all_tasks
from widgets.scene3d import Scene3D
from widgets.source_selector import SourceSelector, describe_spec
from widgets.status_bar import StatusBar

log = logging.getLogger(__name__)

WORKSPACES = ("calibrate", "inspect", "review")
_TITLES = {"calibrate": "Calibrate", "inspect": "Inspect", "review": "Review"}
_GLYPHS = {"calibrate": "\u25ce", "inspect": "\u25c9", "review": "\u2630"}


def ensure_app(argv: list[str] | None = None) -> QApplication:
    """The QApplication (created once) with the Weldscope name, icon and stylesheet."""
    app = QApplication.instance()
    if app is None:
        QApplication.setAttribute(Qt.ApplicationAttribute.AA_ShareOpenGLContexts, True)
        app = QApplication(argv if argv is not None else [sys.argv[0]])
    app.setApplicationName("Weldscope")
    app.setOrganizationName("Weldscope")
    icon = resources.path("weldscope.svg")
    if icon.exists():
        app.setWindowIcon(QIcon(str(icon)))
    if not app.property("weldscope_quit_hook"):
        app.aboutToQuit.connect(close_all_views)
        app.setProperty("weldscope_quit_hook", True)
    if not app.property("weldscope_styled"):
        app.setStyle("Fusion")
        app.setStyleSheet(resources.stylesheet())
        app.setProperty("weldscope_styled", True)
    return app


def close_all_views() -> None:
    """Finalise every 3-D view still open (safety net on quit: VTK must not outlive Qt)."""
    for w in QApplication.allWidgets():
        if isinstance(w, Scene3D) and not w.closed:
            w.close()


def check_display() -> None:
    """Raise InputError with what to do when no display is available (Linux)."""
    from core.errors import InputError

    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) \
            and os.environ.get("QT_QPA_PLATFORM", "") not in ("offscreen", "minimal"):
        raise InputError("No display found (DISPLAY is not set). Start Weldscope from a desktop session, or "
                         "headless with:  xvfb-run -a -s \"-screen 0 1600x1000x24\" weldscope ...")


class _ErrorBanner(QFrame):
    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("errorBanner")
        lay = QHBoxLayout(self)
        lay.setContentsMargins(14, 8, 10, 8)
        icon = QLabel("\u26a0")
        icon.setStyleSheet("font-size: 16pt;")
        self.label = QLabel("")
        self.label.setWordWrap(True)
        self.label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        dismiss = QPushButton("Dismiss")
        dismiss.clicked.connect(self.hide)
        lay.addWidget(icon)
        lay.addWidget(self.label, 1)
        lay.addWidget(dismiss)
        self.hide()

    def show_error(self, text: str) -> None:
        self.label.setText(text)
        self.show()


class MainWindow(QMainWindow):
    workspace_changed = Signal(str)

    def __init__(self, context: AppContext, persist: bool = True, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.context = context
        self.persist = persist
        self._closed = False
        self.setWindowTitle("Weldscope")
        self.setObjectName("mainWindow")
        self.setMinimumSize(1000, 640)
        self.runner = SourceRunner(context, self)

        # ---------------------------------------------------------- toolbar
        tb = QToolBar("Main")
        tb.setObjectName("mainToolBar")
        tb.setMovable(False)
        tb.setFloatable(False)
        self.addToolBar(Qt.ToolBarArea.TopToolBarArea, tb)
        title = QLabel("WELDSCOPE")
        title.setObjectName("appTitle")
        tb.addWidget(title)
        cap = QLabel("Source")
        cap.setObjectName("toolbarCaption")
        tb.addWidget(cap)
        try:
            from core.sim.scenes import available_scenes

            scenes = list(available_scenes())
        except Exception:  # noqa: BLE001 - a broken scene module must not stop the window
            log.exception("listing simulated scenes")
            scenes = []
        self.source_selector = SourceSelector(scenes=scenes, recent_replays=context.settings.get("recent_replays", []))
        self.source_selector.source_requested.connect(self.start_source)
        tb.addWidget(self.source_selector)
        spacer = QWidget()
        spacer.setStyleSheet("background: transparent;")
        spacer.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Preferred)
        tb.addWidget(spacer)
        self.source_info = QLabel("")
        self.source_info.setObjectName("toolbarCaption")
        tb.addWidget(self.source_info)

        # ---------------------------------------------------------- body
        central = QWidget()
        outer = QVBoxLayout(central)
        outer.setContentsMargins(0, 0, 0, 0)
        outer.setSpacing(0)
        self.banner = _ErrorBanner()
        outer.addWidget(self.banner)
        row = QHBoxLayout()
        row.setContentsMargins(0, 0, 0, 0)
        row.setSpacing(0)
        side = QFrame()
        side.setObjectName("sideBar")
        sl = QVBoxLayout(side)
        sl.setContentsMargins(0, 8, 0, 8)
        sl.setSpacing(2)
        self._buttons: dict[str, QToolButton] = {}
        group = QButtonGroup(self)
        group.setExclusive(True)
        for key in WORKSPACES:
            b = QToolButton()
            b.setObjectName("workspaceButton")
            b.setText(f"{_GLYPHS[key]}\n{_TITLES[key]}")
            b.setCheckable(True)
            b.setToolButtonStyle(Qt.ToolButtonStyle.ToolButtonTextOnly)
            b.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Fixed)
            b.clicked.connect(lambda _=False, k=key: self.show_workspace(k))
            group.addButton(b)
            sl.addWidget(b)
            self._buttons[key] = b
        sl.addStretch(1)
        row.addWidget(side)
        self.stack = QStackedWidget()
        row.addWidget(self.stack, 1)
        outer.addLayout(row, 1)
        self.setCentralWidget(central)

        self.calibrate = CalibrationWizard(context)
        self.inspect = InspectWorkspace(context)
        self.review = ReviewWorkspace(context)
        self._pages = {"calibrate": self.calibrate, "inspect": self.inspect, "review": self.review}
        for key in WORKSPACES:
            self.stack.addWidget(self._pages[key])
        self.review.replay_requested.connect(self._on_replay_requested)

        # ---------------------------------------------------------- status
        self.status = StatusBar()
        self.setStatusBar(self.status)
        context.status_message.connect(lambda text: self.status.show_message(text))
        context.source_error.connect(self._on_source_error)
        context.source_changed.connect(self._on_source_changed)
        context.link_state_changed.connect(self.status.set_link)
        self.status.set_link(*context.link_state)
        self.runner.state_changed.connect(self._on_runner_state)
        self.runner.opened.connect(self._on_opened)
        self.runner.recording_changed.connect(lambda on, folder: self.status.set_recording(on, ""))
        self._stats_timer = QTimer(self)
        self._stats_timer.setInterval(500)
        self._stats_timer.timeout.connect(self._update_stats)
        self._stats_timer.start()

        # ---------------------------------------------------------- settings
        geom = context.settings.get("window_geometry")
        if isinstance(geom, str) and geom:
            self.restoreGeometry(QByteArray.fromBase64(geom.encode("ascii")))
        else:
            self.resize(1600, 1000)
        ws = context.settings.get("workspace", "inspect")
        self.show_workspace(ws if ws in WORKSPACES else "inspect")

    # ---------------------------------------------------------------- workspaces
    def show_workspace(self, key: str) -> None:
        if key not in self._pages:
            raise ValueError(f"unknown workspace {key!r}; use one of {', '.join(WORKSPACES)}")
        self.stack.setCurrentWidget(self._pages[key])
        self._buttons[key].setChecked(True)
        self.workspace_changed.emit(key)

    def current_workspace(self) -> str:
        w = self.stack.currentWidget()
        return next(k for k, v in self._pages.items() if v is w)

    def _on_replay_requested(self, path: str) -> None:
        self.show_workspace("inspect")
        self.inspect.select_mode("live")

    # ---------------------------------------------------------------- source
    def start_source(self, spec: str) -> None:
        """Make ``spec`` the active source (non-blocking)."""
        self.banner.hide()
        self.context.request_source(spec)

    def _on_source_changed(self, spec: str) -> None:
        self.source_selector.set_current(spec)
        if spec.startswith("replay:"):
            folder = spec[len("replay:"):]
            recent = [folder] + [r for r in self.context.settings.get("recent_replays", []) if r != folder]
            self.context.settings.set("recent_replays", recent[:8])
        self.status.set_source(describe_spec(spec), "opening")

    def _on_opened(self, name: str, fps: float) -> None:
        self.source_info.setText(f"{name}   nominal {fps:.1f} fps" if fps else name)

    def _on_runner_state(self, state: str) -> None:
        self.status.set_source(describe_spec(self.runner.spec) if self.runner.spec else "none", state)
        if state == "idle":
            self.source_info.setText("")

    def _on_source_error(self, text: str) -> None:
        self.banner.show_error(text)
        self.status.show_message(text, 15000)

    def _update_stats(self) -> None:
        r = self.runner
        self.status.set_fps(r.fps if r.state == "running" else None)
        self.status.set_latency(r.latency_s if r.state == "running" else None)
        if r.recording:
            self.status.set_recording(True, f"{r.recorded_frames} frames")

    # ---------------------------------------------------------------- shutdown
    def shutdown(self, timeout_ms: int = 3000) -> bool:
        """Stop the source and every worker task (bounded) and finalise 3-D views. Idempotent."""
        if self._closed:
            return True
        self._closed = True
        self._stats_timer.stop()
        if self.persist:
            s = self.context.settings
            s.set("window_geometry", bytes(self.saveGeometry().toBase64()).decode("ascii"))
            s.set("workspace", self.current_workspace())
            if self.runner.spec:
                s.set("source", "sim" if self.runner.spec.startswith("sim") else self.runner.spec)
            try:
                s.save()
            except OSError as exc:
                log.warning("could not save settings: %s", exc)
        # pages that run threads of their own (seam tracking: pipeline, link, controller) expose
        # shutdown(); stop them before the source so no offset is sent from a closing window
        for page in self.findChildren(QWidget):
            stop = getattr(page, "shutdown", None)
            if page is not self and callable(stop):
                try:
                    stop()
                except Exception:  # noqa: BLE001 - a failing page must not keep the others running
                    log.exception("shutdown of %s failed", type(page).__name__)
        ok = self.runner.shutdown(timeout_ms)
        ok &= stop_all_tasks(timeout_ms)
        for view in self.findChildren(Scene3D):
            view.close()
        if not ok:
            log.warning("some worker threads did not stop within %d ms", timeout_ms)
        return ok

    def closeEvent(self, event) -> None:  # noqa: N802
        self.shutdown()
        super().closeEvent(event)


def run_gui(source: str | None = None, argv: list[str] | None = None) -> int:
    """Open the main window on ``source`` (default: the last source, else the simulated cell)."""
    check_display()
    app = ensure_app(argv)
    context = AppContext()
    window = MainWindow(context)
    window.show()
    spec = source or context.settings.get("source", "sim") or "sim"
    QTimer.singleShot(0, lambda: window.start_source(spec))
    # Ctrl+C in the terminal closes the window cleanly (Qt's loop would otherwise swallow it)
    import signal

    # (the handler only schedules the close: it may run in the middle of a paint or a VTK render)
    signal.signal(signal.SIGINT, lambda *_: QTimer.singleShot(0, window.close))
    signal.signal(signal.SIGTERM, lambda *_: QTimer.singleShot(0, window.close))
    wake = QTimer()
    wake.timeout.connect(lambda: None)   # lets Python run its signal handlers
    wake.start(250)
    code = app.exec()
    wake.stop()
    window.shutdown()
    finish_threads()
    return int(code)


def finish_threads(timeout_ms: int = 20000) -> bool:
    """Before the process exits: wait (bounded) for reader threads that were still opening a
    source when the window closed (a QThread destroyed while running aborts the process)."""
    from app.source_runner import stop_all_readers

    ok = stop_all_readers(timeout_ms) and stop_all_tasks(timeout_ms)
    if not ok:
        log.warning("worker threads still running after %d ms", timeout_ms)
    return ok
