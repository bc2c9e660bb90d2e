"""What the board-pose calibration pages (Calibrate > Light plane, Calibrate > Hand-eye) share.

Both pages capture board views in a worker, keep one capture / solve task at a time (plus a
preview task beside it), resolve the camera calibration when it changes, draw a 3-D view that is
created the first time there is something to show, and save a versioned calibration file that
marks their wizard step done. :class:`PoseCapturePage` holds that plumbing; each page keeps its
own layout, capture list, overlays, solve and messages.

A subclass sets :attr:`PoseCapturePage.calibration_kind`, builds a ``status_label`` (QLabel),
and for the 3-D view calls :meth:`PoseCapturePage._build_view3d_holder`; it implements
``_refresh()`` (enable / disable the controls), ``_resolve_camera()``, ``_on_frame(frame)`` and
``_camera_changed()``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QLabel, QSizePolicy, QSplitter, QVBoxLayout, QWidget

from app.workers import run_task


def error_text(exc: BaseException) -> str:
    """What the technician reads for a failed task: the message of a WeldscopeError (written for
    them), else the exception named as unexpected."""
    from core.errors import WeldscopeError

    return str(exc) if isinstance(exc, WeldscopeError) else f"Unexpected error: {exc!r}"


class PoseCapturePage(QWidget):
    """Base of the board-pose calibration wizard pages (see the module docstring)."""

    #: the calibration kind the page saves (``context.set_calibration(kind, path)``) and its file name
    calibration_kind: str = ""
    #: style sheet of the status line when it shows an error
    status_error_style: str = "color: #ff6b6b;"
    #: also show every status text in the main window's status bar (``context.status_message``)
    status_to_main_window: bool = False

    def __init__(self, context: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.context = context
        self.scene = None         # the page's simulated scene, made when first needed
        self.spec = None          # calibration_targets TargetSpec of the board
        self.camera = None        # core.camera.CameraModel used for the poses, or None
        self.camera_note = ""     # why that camera (or none) is used, for the status line
        self.saved_path: Path | None = None
        self._task = None         # the capture / solve task (one at a time)
        self._preview_task = None  # the preview task (runs beside it)
        self._latest_frame = None  # the live source's last Frame
        self._scene3d = None      # widgets.scene3d.Scene3D, made on the first draw

    # ------------------------------------------------------------------ hooks for the pages
    def _refresh(self) -> None:
        """Enable / disable the controls for the current state."""
        raise NotImplementedError

    def _resolve_camera(self) -> None:
        """Set ``camera`` and ``camera_note`` from the saved calibration (or the simulator's camera)."""
        raise NotImplementedError

    def _on_frame(self, frame: Any) -> None:
        """A frame arrived from the live source."""
        raise NotImplementedError

    def _camera_changed(self) -> None:
        """The camera calibration changed (``camera`` is already resolved again); tell the technician."""

    def _task_progress(self, fraction: float, text: str) -> None:
        """Progress of the running task (0..1)."""

    # ------------------------------------------------------------------ context
    def _starts_on_sim(self) -> bool:
        """The application's image source is the simulator (so the page starts on its simulated source)."""
        return str(getattr(self.context, "source_spec", "sim")).startswith("sim")

    def _connect_context(self) -> None:
        """Follow the live frames and the calibration changes (when the context has those signals)."""
        if hasattr(self.context, "frame_arrived"):
            self.context.frame_arrived.connect(self._on_frame)
        if hasattr(self.context, "calibration_changed"):
            self.context.calibration_changed.connect(self._on_calibration_changed)

    def _on_calibration_changed(self, kind: str) -> None:
        if kind == "camera":
            self._resolve_camera()
            self._camera_changed()
            self._refresh()

    def _load_saved_camera(self) -> tuple[Any, Exception | None]:
        """The saved camera calibration: (CameraModel or None, the error when the file cannot be read)."""
        try:
            return (self.context.load_camera() if hasattr(self.context, "load_camera") else None), None
        except Exception as exc:  # noqa: BLE001 - a damaged file is reported by the page, not fatal
            return None, exc

    # ------------------------------------------------------------------ status
    def _status(self, text: str, error: bool = False) -> None:
        self.status_label.setText(text)
        self.status_label.setStyleSheet(self.status_error_style if error else "")
        if self.status_to_main_window and hasattr(self.context, "status_message"):
            try:
                self.context.status_message.emit(text)
            except RuntimeError:
                pass

    # ------------------------------------------------------------------ tasks
    def _busy(self) -> bool:
        """A capture / solve task is running (the preview runs beside it)."""
        return self._task is not None and self._task.running

    def _start(self, fn: Callable[..., Any], *args: Any, on_done: Callable[[Any], None] | None = None,
               on_error: Callable[[BaseException, str], None] | None = None, **kwargs: Any) -> None:
        """Run ``fn(*args, **kwargs)`` as the page's task; ``on_done(result)`` or ``on_error(exc, tb)``
        (default :meth:`_task_error`) run after the task slot is freed, then the controls refresh."""
        self._task = run_task(self, fn, *args, on_done=lambda r: self._task_finished(on_done, r),
                              on_error=lambda e, tb: self._task_finished(on_error or self._task_error, e, tb),
                              on_progress=self._task_progress, **kwargs)
        self._refresh()

    def _task_finished(self, callback: Callable[..., None] | None, *args: Any) -> None:
        self._task = None
        if callback is not None:
            callback(*args)
        self._refresh()

    def _task_error(self, exc: BaseException, tb: str) -> None:
        self._status(error_text(exc), error=True)

    # ------------------------------------------------------------------ 3-D view
    def _build_view3d_holder(self, placeholder: str, word_wrap: bool = False) -> QWidget:
        """The 3-D view's place: ``placeholder`` text until the first draw (``view3d_holder``, ``view3d_label``)."""
        self.view3d_holder = QWidget()
        QVBoxLayout(self.view3d_holder).setContentsMargins(0, 0, 0, 0)
        self.view3d_label = QLabel(placeholder)
        if word_wrap:
            self.view3d_label.setWordWrap(True)
        self.view3d_label.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.view3d_holder.layout().addWidget(self.view3d_label)
        return self.view3d_holder

    def _ensure_scene3d(self, splitter: QSplitter | None = None):
        """The 3-D view (made on the first call), or None with the reason in the placeholder when
        pyvista / VTK is not usable here. With ``splitter`` (the one holding the view), the view
        ignores its large size hint and the splitter keeps its sizes."""
        try:
            import pyvista  # noqa: F401 - the pages draw with it

            from widgets.scene3d import Scene3D
        except Exception as exc:  # noqa: BLE001 - no 3-D on this machine
            self.view3d_label.setText(f"3-D view unavailable: {exc}")
            return None
        if self._scene3d is None:
            sizes = splitter.sizes() if splitter is not None else None
            self._scene3d = Scene3D()
            if splitter is not None:
                # The VTK widget's size hint is large: without this the splitter squeezes the centre.
                self._scene3d.setMinimumSize(200, 200)
                self._scene3d.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Ignored)
            self.view3d_label.hide()
            self.view3d_holder.layout().addWidget(self._scene3d)
            if sizes is not None:
                splitter.setSizes(sizes)
        return self._scene3d

    # ------------------------------------------------------------------ save
    def default_path(self) -> Path:
        return Path(self.context.data_dir) / "calibrations" / f"{self.calibration_kind}.json"

    def _save_path(self, path: str | Path | None) -> Path:
        return Path(path) if path is not None else self.default_path()

    def _write_calibration(self, path: Path, save_fn: Callable[[Path, dict], Any], doc: dict) -> bool:
        """Write ``doc`` with ``save_fn(path, doc)`` and mark the step done; False (and a message) when
        the file cannot be written."""
        try:
            save_fn(path, doc)
        except OSError as exc:
            self._status(f"Cannot write {path}: {exc}", error=True)
            return False
        self.saved_path = path
        if hasattr(self.context, "set_calibration"):
            self.context.set_calibration(self.calibration_kind, path)
        return True

    def closeEvent(self, event) -> None:  # noqa: N802
        for task in (self._task, self._preview_task):
            if task is not None:
                task.stop(3000)
        if self._scene3d is not None:
            self._scene3d.close()
        super().closeEvent(event)
