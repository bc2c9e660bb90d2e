"""``weldscope stereo triangulate``: pixel pairs -> world points through a stereo calibration.

    weldscope stereo triangulate --calibration preset.json --pairs pairs.csv --out xyz.csv

``pairs.csv``: columns ``u1,v1,u2,v2`` (left u, v and right u, v in px; a header line is
optional). ``xyz.csv``: ``x_mm,y_mm,z_mm`` in the calibration's world frame, one row per pair,
in the same order; ``nan`` where the pair is outside the calibrated volume. The calibration
may be a preset (dot-matrix) or a classical stereo file.
"""
from __future__ import annotations

import io
import json
import time
from pathlib import Path

import numpy as np

from core.errors import InputError


def register_stereo(sub) -> None:
    p = sub.add_parser("triangulate", help="Triangulate pixel pairs (u1,v1,u2,v2 CSV) to x_mm,y_mm,z_mm.",
                       description="Triangulate left/right pixel pairs through a preset (dot-matrix) or classical "
                                   "stereo calibration file.")
    p.add_argument("--calibration", required=True, help="preset_stereo or classical_stereo JSON")
    p.add_argument("--pairs", required=True, help="CSV with columns u1,v1,u2,v2 (px)")
    p.add_argument("--out", required=True, help="CSV to write: x_mm,y_mm,z_mm")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def read_pairs(path: str | Path) -> np.ndarray:
    """(N, 4) u1, v1, u2, v2 from a CSV (header optional, columns by name when present)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"The pairs file {path} does not exist.") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"The pairs file {path} cannot be read: {exc}.") from None
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        return np.zeros((0, 4))
    first = [c.strip().lower() for c in lines[0].split(",")]
    cols = [0, 1, 2, 3]
    if any(c and not _is_number(c) for c in first):
        try:
            cols = [first.index(n) for n in ("u1", "v1", "u2", "v2")]
        except ValueError:
            raise InputError(f"{path}: the header must name the columns u1,v1,u2,v2 (found: {lines[0].strip()}).") from None
        lines = lines[1:]
    try:
        data = np.loadtxt(io.StringIO("\n".join(lines)), delimiter=",", ndmin=2)
    except ValueError as exc:
        raise InputError(f"{path}: not a numeric CSV of u1,v1,u2,v2 ({exc}).") from None
    if data.size == 0:
        return np.zeros((0, 4))
    if data.shape[1] <= max(cols):
        raise InputError(f"{path}: expected 4 columns u1,v1,u2,v2, found {data.shape[1]}.")
    return data[:, cols]


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def load_stereo_calibration(path: str | Path):
    """A PresetStereoCalibration or ClassicalStereoCalibration by the file's "kind"."""
    from core.calib.classical_stereo import KIND as CLASSICAL, ClassicalStereoCalibration
    from core.calib.preset_stereo import PresetStereoCalibration

    path = Path(path)
    try:
        kind = json.loads(path.read_text(encoding="utf-8")).get("kind")
    except FileNotFoundError:
        raise InputError(f"The calibration file {path} does not exist.") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError) as exc:
        raise InputError(f"The calibration file {path} cannot be read as JSON: {exc}.") from None
    if kind == CLASSICAL:
        return ClassicalStereoCalibration.load(path)
    return PresetStereoCalibration.load(path)


def run(args) -> int:
    from core.io.atomic import write_text_atomic

    cal = load_stereo_calibration(args.calibration)
    pairs = read_pairs(args.pairs)
    t0 = time.perf_counter()
    xyz = cal.triangulate(pairs[:, 0:2], pairs[:, 2:4]) if len(pairs) else np.zeros((0, 3))
    dt = time.perf_counter() - t0
    buf = io.StringIO()
    buf.write("x_mm,y_mm,z_mm\n")
    np.savetxt(buf, xyz, delimiter=",", fmt="%.5f")
    write_text_atomic(args.out, buf.getvalue())
    n_ok = int(np.all(np.isfinite(xyz), axis=1).sum())
    summary = {"pairs": int(len(pairs)), "reconstructed": n_ok, "outside_volume": int(len(pairs) - n_ok),
               "seconds": round(dt, 4), "out": str(args.out), "calibration": str(args.calibration)}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"wrote {args.out}: {n_ok} of {len(pairs)} pairs reconstructed"
              + (f" ({len(pairs) - n_ok} outside the calibrated volume: nan)" if n_ok < len(pairs) else "")
              + f" in {dt * 1000:.0f} ms")
    return 0
