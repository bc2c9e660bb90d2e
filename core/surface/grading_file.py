"""The grading file: versioned JSON with the thresholds of ``core.surface.grading.GradingTable``.

Format (schema_version 1), documented in docs/surface.md::

    {"schema_version": 1, "kind": "weldscope.grading",
     "labels": ["smooth", "rough", "very rough"],
     "primary": {"feature": "dtc", "thresholds": [t1, t2], "ranges": {label: [min, max]}},
     "others": [{"feature": "Sa_um", "thresholds": [...|null], "ranges": {...}}],
     "conditions": {"spacing_mm": 0.05, "spacing_y_mm": 0.05, "cutoff_mm": 0.8, "dtc_lmax": 5, "dtc_gamma": 2.5,
                    "segment_mm": 5.0},
     "references": {...what it was calibrated on...}, "created": "ISO date", "version": 1}

``spacing_mm`` is the x spacing (across the weld), ``spacing_y_mm`` the y spacing (along it, the
profile pitch); a file without ``spacing_y_mm`` (the first files) is for a square grid.

The shipped tables are ``resources/grading_*.json`` (``load_gradings``): the default
(``grading_default.json``, 0.05 mm square) and one per further sampling grid.
"""
from __future__ import annotations

import json
from pathlib import Path

from core.errors import InputError
from core.io.atomic import write_json_atomic
from core.surface.grading import FeatureThresholds, GradingTable

SCHEMA_VERSION = 1
KIND = "weldscope.grading"
RESOURCES = Path(__file__).resolve().parents[2] / "resources"
DEFAULT_PATH = RESOURCES / "grading_default.json"
PATTERN = "grading_*.json"


def to_dict(t: GradingTable) -> dict:
    def ft(f: FeatureThresholds) -> dict:
        return {"feature": f.feature, "thresholds": f.thresholds, "ranges": f.ranges}

    return {
        "schema_version": SCHEMA_VERSION, "kind": KIND, "labels": t.labels, "primary": ft(t.primary),
        "others": [ft(o) for o in t.others],
        "conditions": {"spacing_mm": t.spacing_mm, "spacing_y_mm": t.spacing_y_mm, "cutoff_mm": t.cutoff_mm, "dtc_lmax": t.dtc_lmax,
                       "dtc_gamma": t.dtc_gamma, "segment_mm": t.segment_mm},
        "references": t.references, "created": t.created, "version": t.version,
    }


def from_dict(d: dict, source: str = "the grading file") -> GradingTable:
    if not isinstance(d, dict) or d.get("kind") != KIND:
        raise InputError(f"{source} is not a Weldscope grading file (no \"kind\": \"{KIND}\").")
    if d.get("schema_version") != SCHEMA_VERSION:
        raise InputError(f"{source} has schema_version {d.get('schema_version')!r}; this Weldscope reads version "
                         f"{SCHEMA_VERSION}. Recalibrate the grading or update Weldscope.")
    try:
        labels = list(d["labels"])
        p = d["primary"]
        prim = FeatureThresholds(p["feature"], list(p["thresholds"]), dict(p.get("ranges", {})))
        if len(prim.thresholds) != len(labels) - 1:
            raise InputError(f"{source}: {len(labels)} grades need {len(labels) - 1} thresholds, found {len(prim.thresholds)}.")
        others = [FeatureThresholds(o["feature"], list(o["thresholds"]), dict(o.get("ranges", {}))) for o in d.get("others", [])]
        c = d["conditions"]
        sy = c.get("spacing_y_mm")
        return GradingTable(labels=labels, primary=prim, others=others, spacing_mm=float(c["spacing_mm"]),
                            cutoff_mm=float(c["cutoff_mm"]), dtc_lmax=int(c["dtc_lmax"]), dtc_gamma=float(c["dtc_gamma"]),
                            segment_mm=float(c["segment_mm"]), references=d.get("references", {}),
                            created=str(d.get("created", "")), version=int(d.get("version", 1)),
                            spacing_y_mm=None if sy is None else float(sy))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{source} is damaged or incomplete ({exc!r}); recalibrate the grading.") from None


def load_grading(path: str | Path | None = None) -> GradingTable:
    """Read a grading file (default: resources/grading_default.json)."""
    p = Path(path) if path is not None else DEFAULT_PATH
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"grading file {p} does not exist.") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"grading file {p} is not valid JSON ({exc.msg}, line {exc.lineno}).") from None
    t = from_dict(d, f"grading file {p}")
    t.source = str(p)
    return t


def load_gradings(folder: str | Path | None = None) -> tuple[list[GradingTable], list[str]]:
    """Every grading table in ``folder`` (default: resources/) named ``grading_*.json``, the default
    first, and a message for each file that could not be read (the others are still used)."""
    from core.errors import WeldscopeError

    root = Path(folder) if folder is not None else RESOURCES
    files = sorted(root.glob(PATTERN), key=lambda q: (q.name != DEFAULT_PATH.name, q.name))
    tables, problems = [], []
    for f in files:
        try:
            tables.append(load_grading(f))
        except WeldscopeError as exc:
            problems.append(str(exc))
    return tables, problems


def save_grading(path: str | Path, table: GradingTable) -> Path:
    """Write the table atomically."""
    return write_json_atomic(path, to_dict(table))
