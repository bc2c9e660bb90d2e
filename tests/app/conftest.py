"""Fixtures shared by the GUI tests."""
from __future__ import annotations

import pytest


@pytest.fixture
def env(tmp_path, monkeypatch):
    """Settings and data in a temporary folder, so a test never touches the user's files."""
    monkeypatch.setenv("WELDSCOPE_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.setenv("WELDSCOPE_DATA_DIR", str(tmp_path / "data"))
    return tmp_path
