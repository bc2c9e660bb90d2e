"""The PySide6 refcount guard keeps None/True/False alive through many void calls and emits."""
from __future__ import annotations

import subprocess
import sys
import textwrap


REPO = __import__("pathlib").Path(__file__).resolve().parents[2]


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          timeout=60, cwd=str(REPO))


def test_guard_survives_heavy_void_calls_and_emits():
    # in a fresh interpreter: 20 000 void calls and emits would exhaust None/True without the guard
    probe = _run("""
        import sys
        from widgets.qt_refcount_guard import refcount_drift
        d = refcount_drift(100)
        print("drift", d[0], d[1], sys.version_info >= (3, 12))
    """)
    assert probe.returncode == 0, probe.stderr[-2000:]
    _, dn, dt, new_python = probe.stdout.split()
    if int(dn) < -50 and new_python == "False":   # about -1 per call: the bug is present
        # the bug is present here: without the guard the same loop must abort
        # (the module file is loaded directly: importing the widgets package applies the guard)
        bare = _run("""
            import importlib.util
            spec = importlib.util.spec_from_file_location("g", "widgets/qt_refcount_guard.py")
            g = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(g)
            for _ in range(50):
                g.refcount_drift(400)
            print("survived")
        """)
        assert bare.returncode != 0 and "dealloc" in bare.stderr, bare.stdout
    code = textwrap.dedent("""
        import os, sys
        os.environ["QT_QPA_PLATFORM"] = "offscreen"
        from widgets.qt_refcount_guard import apply, refcount_drift
        apply()
        from PySide6.QtCore import QCoreApplication
        app = QCoreApplication([])
        for _ in range(50):
            refcount_drift(400)
        print("survived", sys.getrefcount(None) > 1 << 40, sys.getrefcount(True) > 1 << 40)
    """)
    out = _run(code)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "survived True True" in out.stdout


def test_apply_is_idempotent():
    from widgets.qt_refcount_guard import apply

    apply()
    before = sys.getrefcount(None)
    assert apply() is False
    assert abs(sys.getrefcount(None) - before) < 1000
