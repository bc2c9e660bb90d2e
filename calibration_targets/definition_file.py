"""JSON definition files of calibration targets: reading, checking and writing them.

What ``calibration_targets.spec.TargetSpec`` (boards, circle grids) and
``calibration_targets.dot_matrix.DotMatrixTarget`` share: a small JSON object with
``"schema_version": 1`` and the fields of a frozen dataclass (docs/targets.md). Errors are
``InputError`` naming the file (or the ``source`` given) and the problem; writes are atomic
(``core.io.atomic.write_json_atomic``), so an existing definition is never damaged.
"""
from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, TypeVar

from core.errors import InputError
from core.io.atomic import write_json_atomic

SCHEMA_VERSION = 1

T = TypeVar("T")


def read_definition(path: str | Path, what: str = "Target definition") -> Any:
    """The parsed JSON of a definition file; ``what`` starts the error messages ("Target definition")."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{what} {path} does not exist.") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{what} {path} cannot be read as JSON: {exc}.") from None


def save_definition(path: str | Path, definition: Mapping[str, Any]) -> Path:
    """Write a definition (a JSON-ready dict with its schema_version) atomically; returns the path."""
    return write_json_atomic(path, dict(definition))


def build_definition(
    cls: Callable[..., T],
    d: Mapping[str, Any],
    source: str,
    converters: Mapping[str, Callable[[Any], Any]],
    required: Iterable[str] = (),
    also_allowed: Iterable[str] = ("schema_version",),
    version_label: str = "schema_version",
) -> T:
    """``cls(**fields)`` from a definition dict ``d`` (a JSON object), checked field by field.

    Checks, in this order, each failure an InputError starting with ``source``: the
    ``schema_version`` (missing = this version; ``version_label`` names it in the message),
    fields that are not ``cls`` dataclass fields nor ``also_allowed`` (a typo would otherwise be
    ignored), the ``required`` fields, the ``converters`` (field -> int / float / ..., "a
    number field is not a number"), then ``cls``'s own validation (its InputError is prefixed).
    """
    version = d.get("schema_version", SCHEMA_VERSION)
    if version != SCHEMA_VERSION:
        raise InputError(f"{source}: {version_label} {version} is not supported (this Weldscope reads {SCHEMA_VERSION}).")
    known = {f.name for f in fields(cls)}
    unknown = set(d) - known - set(also_allowed)
    if unknown:
        raise InputError(f"{source}: unknown field(s) {', '.join(sorted(unknown))}. Known: {', '.join(sorted(known))}.")
    missing = set(required) - set(d)
    if missing:
        raise InputError(f"{source}: missing field(s) {', '.join(sorted(missing))}.")
    kw = {k: v for k, v in d.items() if k in known}
    try:
        for k, convert in converters.items():
            if k in kw:
                kw[k] = convert(kw[k])
    except (TypeError, ValueError) as exc:
        raise InputError(f"{source}: a number field is not a number ({exc}).") from None
    try:
        return cls(**kw)
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None


def find_definition(name_or_path: str, load: Callable[[Path], T], standard: Callable[[], Mapping[str, T]],
                    what: str = "target definition") -> T:
    """A definition by ``.json`` path (``load``) or by the name of a standard one (``standard()``).

    InputError "No <what> '<name>'. Give a .json file or one of: <standard names>." otherwise.
    """
    p = Path(name_or_path)
    if p.suffix.lower() == ".json" and p.exists():
        return load(p)
    std = standard()
    if name_or_path in std:
        return std[name_or_path]
    raise InputError(f"No {what} '{name_or_path}'. Give a .json file or one of: {', '.join(std) or '(none)'}.")
