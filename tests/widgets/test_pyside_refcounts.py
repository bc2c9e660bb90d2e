"""Regression guard for the PySide6 pin (pyproject.toml: PySide6 < 6.12).

PySide6 6.12.0 on Python 3.11 hands ``None`` to Python without a reference on every void Qt
call, and ``True`` on every ``Signal.emit``; a busy GUI then aborts with "none_dealloc". This
test fails if the installed PySide6 has that bug, so an upgrade cannot slip it back in.
"""
from __future__ import annotations

import subprocess
import sys
import textwrap


def test_void_calls_and_emits_keep_refcounts():
    code = textwrap.dedent("""
        import os, sys
        os.environ["QT_QPA_PLATFORM"] = "offscreen"
        from PySide6.QtCore import QObject, Signal
        from PySide6.QtWidgets import QApplication, QLabel
        app = QApplication([])
        label = QLabel()
        class Emitter(QObject):
            changed = Signal(int)
        e = Emitter()
        n0, t0 = sys.getrefcount(None), sys.getrefcount(True)
        for i in range(500):
            label.setText("x")
            label.update()
        n1 = sys.getrefcount(None)
        for i in range(500):
            e.changed.emit(i)
        t1 = sys.getrefcount(True)
        print(n1 - n0, t1 - t0)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    dn, dt = (int(v) for v in out.stdout.split())
    assert dn > -100 and dt > -100, f"PySide6 drops references (None {dn}, True {dt} over 500 calls): keep PySide6 < 6.12"
