"""Reusable Qt views that know nothing about where their data comes from."""
from widgets.qt_refcount_guard import apply as _apply_refcount_guard

# PySide6 6.12 on Python 3.11 leaks a reference to None per void call (see qt_refcount_guard).
_apply_refcount_guard()
