"""The seam-window classifier model file (versioned JSON), see docs/seam-tracking.md.

    {
      "format": "weldscope-seam-svm",
      "schema_version": 1,
      "window": {"width_px": 64, "height_px": 128, "stride_px": 8},
      "features": {"hog": {"cell_px": 8, "block_cells": 2, "bins": 9, "norm": "L2-Hys", "dim": 3780},
                   "lbp": {"cell_px": 32, "bins": 256, "neighbours": 8, "dim": 2048}},
      "anchor_px": [32, 40],           # where the seam-pool meeting point sits in a positive window
      "hog": {"w": "<base64 float32 little-endian>", "b": -0.7, "threshold": 0.0},
      "lbp": {"w": "<base64 ...>", "b": -0.3, "threshold": 0.0},
      "training_report": {...}        # counts, held-out accuracies, generator settings, date
    }

Weights are stored as base64 of little-endian float32 (a 3780 + 2048 weight model is ~31 kB).
"""
from __future__ import annotations

import base64
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core.errors import CompatibilityError, InputError
from core.io.atomic import write_json_atomic
from core.seam.seam_roi import HOG_DIM, LBP_DIM, STRIDE, WIN_H, WIN_W

FORMAT_NAME = "weldscope-seam-svm"
SCHEMA_VERSION = 1
DEFAULT_MODEL = Path(__file__).resolve().parents[2] / "resources" / "models" / "seam_svm_v1.json"
#: where the seam point sits inside a positive (seam-pool junction) window, px from the top-left
ANCHOR_PX = (32, 40)


@dataclass
class SeamModel:
    """Two linear SVMs (HOG and LBP) scoring 64 x 128 windows; score > threshold = seam window."""

    hog_w: np.ndarray
    hog_b: float
    lbp_w: np.ndarray
    lbp_b: float
    hog_threshold: float = 0.0
    lbp_threshold: float = 0.0
    anchor_px: tuple[int, int] = ANCHOR_PX
    report: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.hog_w = np.asarray(self.hog_w, np.float32).ravel()
        self.lbp_w = np.asarray(self.lbp_w, np.float32).ravel()
        if self.hog_w.size != HOG_DIM or self.lbp_w.size != LBP_DIM:
            raise CompatibilityError(
                f"seam model has {self.hog_w.size} HOG and {self.lbp_w.size} LBP weights; this version "
                f"needs {HOG_DIM} and {LBP_DIM} (64 x 128 windows). Retrain with 'weldscope train-seam'.")


def _enc(a: np.ndarray) -> str:
    return base64.b64encode(np.asarray(a, "<f4").tobytes()).decode("ascii")


def _dec(s: str, n: int, what: str, path: Path) -> np.ndarray:
    try:
        a = np.frombuffer(base64.b64decode(s), "<f4").astype(np.float32)
    except (ValueError, TypeError) as exc:
        raise InputError(f"{path}: the {what} weights are damaged ({exc}); retrain or restore the file.") from exc
    if a.size != n:
        raise CompatibilityError(f"{path}: {a.size} {what} weights, expected {n}; retrain with 'weldscope train-seam'.")
    return a


def model_to_dict(model: SeamModel) -> dict:
    return {
        "format": FORMAT_NAME,
        "schema_version": SCHEMA_VERSION,
        "window": {"width_px": WIN_W, "height_px": WIN_H, "stride_px": STRIDE},
        "features": {
            "hog": {"cell_px": 8, "block_cells": 2, "block_stride_px": 8, "bins": 9, "unsigned": True,
                    "norm": "L2-Hys", "clip": 0.2, "dim": HOG_DIM},
            "lbp": {"cell_px": 32, "bins": 256, "neighbours": 8, "normalised_by": "cell pixel count", "dim": LBP_DIM},
        },
        "anchor_px": list(model.anchor_px),
        "hog": {"w": _enc(model.hog_w), "b": float(model.hog_b), "threshold": float(model.hog_threshold)},
        "lbp": {"w": _enc(model.lbp_w), "b": float(model.lbp_b), "threshold": float(model.lbp_threshold)},
        "training_report": model.report,
    }


def save_model(path: str | Path, model: SeamModel) -> Path:
    """Write the model atomically (never damages an existing file)."""
    return write_json_atomic(Path(path), model_to_dict(model))


def load_model(path: str | Path | None = None) -> SeamModel:
    """Load a model file (default: the model shipped in resources/models/)."""
    p = Path(path) if path is not None else DEFAULT_MODEL
    if not p.exists():
        raise InputError(f"Seam model {p} does not exist. Train one with 'weldscope train-seam --out {p}' "
                         "or omit --model to use the default model.")
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"Seam model {p} cannot be read ({exc}); restore it or retrain.") from exc
    if not isinstance(d, dict) or d.get("format") != FORMAT_NAME:
        d = d if isinstance(d, dict) else {}
        raise InputError(f"{p} is not a Weldscope seam model (format {d.get('format')!r}).")
    try:
        version = int(d.get("schema_version", 0))
    except (TypeError, ValueError):
        raise InputError(f"Seam model {p} has a schema_version that is not a number "
                         f"({d.get('schema_version')!r}); restore the file or retrain.") from None
    if version > SCHEMA_VERSION:
        raise CompatibilityError(f"{p} was written by a newer Weldscope (seam model schema {version}, "
                                 f"this version reads {SCHEMA_VERSION}); update Weldscope.")
    fix = (f"Restore the file, or retrain with 'weldscope train-seam --out {p}' (or omit --model to use the "
           "shipped model).")
    missing = [k for k in ("window", "hog", "lbp") if not isinstance(d.get(k), dict)]
    if missing:
        raise InputError(f"Seam model {p} is incomplete: it lacks {', '.join(repr(k) for k in missing)} (a model "
                         "file holds the window size and the HOG and LBP classifier weights, "
                         f"docs/seam-tracking.md). {fix}")
    win = d["window"]
    size = (win.get("width_px"), win.get("height_px"))
    if None in size:
        raise InputError(f"Seam model {p} does not say its window size ('window' needs 'width_px' and "
                         f"'height_px'). {fix}")
    if size != (WIN_W, WIN_H):
        raise CompatibilityError(f"{p} classifies {size[0]} x {size[1]} px windows; this version uses "
                                 f"{WIN_W} x {WIN_H}. Retrain with 'weldscope train-seam'.")
    try:
        parts = {}
        for key in ("hog", "lbp"):
            c = d[key]
            parts[key] = (c["w"], float(c["b"]), float(c.get("threshold", 0.0)))
        anchor = tuple(int(v) for v in d.get("anchor_px", ANCHOR_PX))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"Seam model {p} is damaged: the classifier entry {exc} is missing or not a number. "
                         f"{fix}") from exc
    return SeamModel(
        hog_w=_dec(parts["hog"][0], HOG_DIM, "HOG", p), hog_b=parts["hog"][1],
        lbp_w=_dec(parts["lbp"][0], LBP_DIM, "LBP", p), lbp_b=parts["lbp"][1],
        hog_threshold=parts["hog"][2], lbp_threshold=parts["lbp"][2],
        anchor_px=anchor, report=d.get("training_report", {}),
    )
