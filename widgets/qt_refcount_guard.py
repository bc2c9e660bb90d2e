"""Guard against a PySide6 6.12 reference-count bug on Python < 3.12.

Checked on this project's machine (PySide6 6.12.0, Python 3.11):
- every call of a Qt method that returns ``void`` (``QLabel.setText``, ``QWidget.update``,
  ``QTimer.start``, ``QCoreApplication.processEvents``, ``QTest.qWait`` ...) hands ``None`` to
  Python without taking a reference: ``sys.getrefcount(None)`` falls by one per call;
- every ``Signal.emit(...)`` does the same with its ``True`` result.
Python 3.12+ made None/True/False immortal, which hides the bug there; on 3.11 a busy GUI, a
``processEvents`` loop or a fast signal drives the count to zero and the process aborts with
"Fatal Python error: none_dealloc: deallocating None" (or ``bool_dealloc``), sometimes only
at interpreter exit.

``apply()`` gives None, True and False a huge reference count once (what Python 3.12 does by
design: these singletons are never deallocated anyway), so the drift can never reach zero.
No-op on Python >= 3.12 and on repeated calls. Pure ctypes; no Qt import.
"""
from __future__ import annotations

import ctypes
import sys

_BOOST = 1 << 50   # decades of void calls at 1e6 per second
_applied = False


def refcount_drift(calls: int = 200) -> tuple[int, int]:
    """Measured change of (None's, True's) refcount over ``calls`` void Qt calls and ``calls``
    signal emissions (negative = the bug)."""
    from PySide6.QtCore import QObject, Signal

    class _Emitter(QObject):
        sig = Signal(int)

    o = _Emitter()
    n0, t0 = sys.getrefcount(None), sys.getrefcount(True)
    for _ in range(calls):
        o.setObjectName("x")
        o.sig.emit(1)
    return sys.getrefcount(None) - n0, sys.getrefcount(True) - t0


def apply() -> bool:
    """Make None, True and False effectively immortal on Python < 3.12. True if it changed anything."""
    global _applied
    if _applied or sys.version_info >= (3, 12) or sys.implementation.name != "cpython":
        return False
    for singleton in (None, True, False):
        ctypes.c_ssize_t.from_address(id(singleton)).value += _BOOST
    _applied = True
    return True
