"""The design's layout rules: core/ never imports Qt; the top-level folders exist."""
from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
QT_MODULES = {"PySide6", "PyQt5", "PyQt6", "shiboken6", "pyvistaqt", "pyqtgraph", "qtpy"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def test_core_imports_no_qt():
    offenders = {
        str(p.relative_to(REPO)): sorted(_imports(p) & QT_MODULES)
        for p in (REPO / "core").rglob("*.py")
        if _imports(p) & QT_MODULES
    }
    assert not offenders, f"core/ must not import Qt: {offenders}"


def test_top_level_layout():
    for d in ["app", "widgets", "core", "calibration_targets", "resources", "tests", "packaging", "bench", "docs"]:
        assert (REPO / d).is_dir(), d


def test_layout_check_detects_qt(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from PySide6 import QtCore\n")
    assert _imports(bad) & QT_MODULES
