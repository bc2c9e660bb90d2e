"""Progress and cancellation for long core computations (no Qt here).

Long functions take ``progress: Progress | None``. They call ``progress.update(fraction, text)``
now and then, which raises ``Cancelled`` when the user asked to stop. The GUI's worker wraps a
Progress whose callback emits a Qt signal; the CLI passes None or a printing one.
"""
from __future__ import annotations

import threading
from typing import Callable

from core.errors import WeldscopeError


class Cancelled(WeldscopeError):
    """The user cancelled the computation; nothing was saved."""


class Progress:
    def __init__(self, callback: Callable[[float, str], None] | None = None) -> None:
        self._callback = callback
        self._cancel = threading.Event()

    def cancel(self) -> None:
        self._cancel.set()

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()

    def update(self, fraction: float, text: str = "") -> None:
        """Report progress in [0, 1]; raises Cancelled when cancel() was called."""
        if self._cancel.is_set():
            raise Cancelled("Cancelled by the user; nothing was saved.")
        if self._callback is not None:
            self._callback(max(0.0, min(1.0, float(fraction))), text)


def report(progress: Progress | None, fraction: float, text: str = "") -> None:
    """``progress.update`` when a Progress was given."""
    if progress is not None:
        progress.update(fraction, text)
