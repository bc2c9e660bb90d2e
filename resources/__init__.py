"""Application resources: the icon (``weldscope.svg``) and the stylesheet (``style.qss``)."""
from __future__ import annotations

from pathlib import Path

RESOURCES = Path(__file__).resolve().parent


def path(name: str) -> Path:
    """Absolute path of resource ``name`` (e.g. "style.qss")."""
    return RESOURCES / name


def stylesheet() -> str:
    """The application stylesheet text ("" when the file is missing); ``@RES@`` in it is
    replaced by this folder's path (for the arrow and tick images)."""
    p = path("style.qss")
    if not p.exists():
        return ""
    return p.read_text(encoding="utf-8").replace("@RES@", RESOURCES.as_posix())
