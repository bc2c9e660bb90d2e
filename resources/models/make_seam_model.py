"""Regenerate the default seam-window model ``resources/models/seam_svm_v1.json``.

    .venv/bin/python -m resources.models.make_seam_model [--frames 100] [--seed 1] [--out FILE]

Trains the HOG and LBP linear SVMs of paper 003 (section 5.1) on windows the K-TIG simulator
labels itself (core.seam.training.simulated_windows: 100 frames, about 1000 positive and 1300
negative windows over varied gaps, currents, pools and noise), and writes the versioned model
file with its training report (held-out accuracies). Deterministic for a given seed. Takes
about a minute. The same is available as ``weldscope train-seam``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from core.seam.model_file import DEFAULT_MODEL, save_model
from core.seam.training import simulated_windows, train_seam_model


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=DEFAULT_MODEL)
    a = ap.parse_args(argv)
    windows, settings = simulated_windows(a.frames, seed=a.seed)
    model = train_seam_model(windows, settings)
    save_model(a.out, model)
    print(json.dumps({"out": str(a.out), "positives": model.report["positives"],
                      "negatives": model.report["negatives"], "held_out": model.report["held_out"]}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
