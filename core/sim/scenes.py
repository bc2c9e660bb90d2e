"""Registry of simulated scenes.

A scene is an object with ``render(index: int) -> Frame`` (Frame.meta["truth"] holds the ground
truth), ``nominal_fps`` and ``name``. Modules under ``core/sim/`` register factories with
``@register_scene("name")``; ``available_scenes()`` imports them all, so adding a scene is
adding a module.
"""
from __future__ import annotations

import importlib
import pkgutil
from typing import Any, Callable

_SCENES: dict[str, Callable[..., Any]] = {}
_DESCRIPTIONS: dict[str, str] = {}


def register_scene(name: str, description: str = "") -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator: register a scene factory ``f(seed=0, **options) -> scene`` under ``name``."""

    def deco(factory: Callable[..., Any]) -> Callable[..., Any]:
        _SCENES[name] = factory
        doc_lines = (factory.__doc__ or "").strip().splitlines()
        _DESCRIPTIONS[name] = description or (doc_lines[0] if doc_lines else "")
        return factory

    return deco


def _discover() -> None:
    import core.sim as pkg

    for mod in pkgutil.iter_modules(pkg.__path__):
        if mod.name not in ("scenes", "render", "sensor"):
            importlib.import_module(f"core.sim.{mod.name}")


def available_scenes() -> dict[str, str]:
    """Scene names and one-line descriptions."""
    _discover()
    return dict(sorted(_DESCRIPTIONS.items()))


def make_scene(name: str, **options: Any) -> Any:
    """Build the scene ``name``; raises InputError listing the known scenes if unknown."""
    from core.errors import InputError

    _discover()
    if name not in _SCENES:
        raise InputError(f"Unknown simulated scene '{name}'. Known scenes: {', '.join(sorted(_SCENES))}.")
    return _SCENES[name](**options)
