"""Fixtures shared by the GUI tests."""
from __future__ import annotations

import pytest


@pytest.fixture
def env(tmp_path, monkeypatch):
    """Settings and data in a temporary folder, so a test never touches the user's files."""
    monkeypatch.setenv("WELDSCOPE_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.setenv("WELDSCOPE_DATA_DIR", str(tmp_path / "data"))
    return tmp_path


@pytest.fixture
def show_page(qtbot):
    """``show_page(widget, size=None)``: register the widget with qtbot, resize it to ``size``
    (w, h px) when given, show it and wait until it is exposed; returns the widget."""

    def show(widget, size=None):
        qtbot.addWidget(widget)
        if size is not None:
            widget.resize(*size)
        widget.show()
        qtbot.waitExposed(widget)
        return widget

    return show
