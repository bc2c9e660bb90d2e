"""Extension points of the GUI: calibration steps and inspect modes.

A calibration step is a module ``app/calibrate/steps/<name>.py`` that defines
``STEP = CalibrationStep(...)``; an inspect mode is ``app/inspect/modes/<name>.py`` defining
``MODE = InspectMode(...)``. The main window discovers them, so each feature adds its own
module and touches no shared file.

Factories are called on the GUI thread as ``factory(context)`` with the ``AppContext`` and
return a QWidget. A step page reports completion by calling
``context.set_calibration(step.key, path)`` after it saved its file; the wizard then shows the
step as done, and steps that depend on it as stale.
"""
from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass, field
from typing import Any, Callable


@dataclass(frozen=True)
class CalibrationStep:
    key: str                 #: calibration kind, e.g. "camera", "light_plane", "hand_eye", "preset_stereo"
    title: str               #: shown in the page list
    order: int               #: position in the wizard (10, 20, ...)
    factory: Callable[[Any], Any]
    depends_on: tuple[str, ...] = field(default_factory=tuple)
    description: str = ""


@dataclass(frozen=True)
class InspectMode:
    key: str                 #: e.g. "profile", "seam", "pool", "surface"
    title: str
    order: int
    factory: Callable[[Any], Any]
    description: str = ""


def _collect(package: str, attr: str) -> list:
    pkg = importlib.import_module(package)
    found = []
    for mod in pkgutil.iter_modules(pkg.__path__):
        module = importlib.import_module(f"{package}.{mod.name}")
        item = getattr(module, attr, None)
        if item is not None:
            found.append(item)
    return sorted(found, key=lambda s: (s.order, s.key))


def calibration_steps() -> list[CalibrationStep]:
    return _collect("app.calibrate.steps", "STEP")


def inspect_modes() -> list[InspectMode]:
    return _collect("app.inspect.modes", "MODE")
