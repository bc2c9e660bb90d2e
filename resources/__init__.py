"""Application resources: the icon (``weldscope.svg``) and the stylesheet (``style.qss``)."""
from __future__ import annotations

from pathlib import Path

RESOURCES = Path(__file__).resolve().parent


def path(name: str) -> Path:
    """Absolute path of resource ``name`` (e.g. "style.qss")."""
    return RESOURCES / name


def stylesheet() -> str:
    """The application stylesheet text ("" when the file is missing)."""
    p = path("style.qss")
    return p.read_text(encoding="utf-8") if p.exists() else ""
