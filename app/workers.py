"""Run long work off the GUI thread, with progress, cancel and a bounded stop.

    task = run_task(parent, core_fn, arg1, kw=..., on_done=..., on_error=..., on_progress=...)
    task.cancel()

``core_fn`` receives ``progress=`` (a core.progress.Progress) as a keyword argument when it
accepts one. Results and errors come back on the GUI thread through Qt signals. Every task is
tracked so the main window can stop them all (``stop_all_tasks``) before it closes: a QThread
still running when its owner dies would abort the process.
"""
from __future__ import annotations

import inspect
import traceback
from typing import Any, Callable

from PySide6.QtCore import QObject, QThread, Signal, Slot

from core.progress import Progress

_LIVE_TASKS: set["Task"] = set()


class _Worker(QObject):
    done = Signal(object)
    failed = Signal(object, str)
    progressed = Signal(float, str)

    def __init__(self, fn: Callable[..., Any], args: tuple, kwargs: dict, progress: Progress) -> None:
        super().__init__()
        self._fn, self._args, self._kwargs, self._progress = fn, args, kwargs, progress

    @Slot()
    def run(self) -> None:
        try:
            kwargs = dict(self._kwargs)
            try:
                params = inspect.signature(self._fn).parameters
                if "progress" in params:
                    kwargs["progress"] = self._progress
            except (TypeError, ValueError):
                pass
            self.done.emit(self._fn(*self._args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - every failure goes back to the GUI
            self.failed.emit(exc, traceback.format_exc())


class Task(QObject):
    """A running background computation. Signals arrive on the thread that created it."""

    finished = Signal(object)
    error = Signal(object, str)
    progress = Signal(float, str)

    def __init__(self, fn: Callable[..., Any], *args: Any, parent: QObject | None = None, **kwargs: Any) -> None:
        super().__init__(parent)
        self._progress_obj = Progress(lambda f, t: self._worker.progressed.emit(f, t))
        self._thread = QThread()
        self._worker = _Worker(fn, args, kwargs, self._progress_obj)
        self._worker.moveToThread(self._thread)
        self._thread.started.connect(self._worker.run)
        self._worker.done.connect(self._on_done)
        self._worker.failed.connect(self._on_failed)
        self._worker.progressed.connect(self.progress)
        self.running = False

    def start(self) -> "Task":
        _LIVE_TASKS.add(self)
        self.running = True
        self._thread.start()
        return self

    def cancel(self) -> None:
        self._progress_obj.cancel()

    def stop(self, timeout_ms: int = 3000) -> bool:
        """Ask to cancel and wait up to ``timeout_ms``; True when the thread has ended."""
        self.cancel()
        self._thread.quit()
        ok = self._thread.wait(timeout_ms)
        if ok:
            _LIVE_TASKS.discard(self)
        return ok

    def _finish_thread(self) -> None:
        self.running = False
        self._thread.quit()
        self._thread.wait(5000)
        _LIVE_TASKS.discard(self)

    @Slot(object)
    def _on_done(self, result: object) -> None:
        self._finish_thread()
        self.finished.emit(result)

    @Slot(object, str)
    def _on_failed(self, exc: object, tb: str) -> None:
        self._finish_thread()
        self.error.emit(exc, tb)


def run_task(
    parent: QObject | None,
    fn: Callable[..., Any],
    *args: Any,
    on_done: Callable[[Any], None] | None = None,
    on_error: Callable[[BaseException, str], None] | None = None,
    on_progress: Callable[[float, str], None] | None = None,
    **kwargs: Any,
) -> Task:
    """Start ``fn(*args, **kwargs)`` in a worker thread and return its Task."""
    task = Task(fn, *args, parent=parent, **kwargs)
    if on_done:
        task.finished.connect(on_done)
    if on_error:
        task.error.connect(on_error)
    if on_progress:
        task.progress.connect(on_progress)
    return task.start()


def live_tasks() -> int:
    return len(_LIVE_TASKS)


def stop_all_tasks(timeout_ms: int = 3000) -> bool:
    """Stop every running task (bounded wait each); True when all ended."""
    ok = True
    for task in list(_LIVE_TASKS):
        ok &= task.stop(timeout_ms)
    return ok
