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

NAMES = ("u1", "v1", "u2", "v2")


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
    """(N, 4) u1, v1, u2, v2 (px) from a CSV.

    A header line is optional (columns are then taken by name, in any order, other columns
    ignored); without one the file must have exactly the 4 columns u1,v1,u2,v2. Blank lines and
    ``#`` comments are skipped. Every row needs a number in each column (``nan`` is accepted and
    gives a ``nan`` point); an error names the file's 1-based line number and the column.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"The pairs file {path} does not exist.") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"The pairs file {path} cannot be read: {exc}.") from None
    rows = [(k + 1, ln) for k, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        return np.zeros((0, 4))
    first = [c.strip().lower() for c in rows[0][1].split(",")]
    cols, n_fields, header = [0, 1, 2, 3], 4, False
    if any(c and not _is_number(c) for c in first):
        header = True
        try:
            cols = [first.index(n) for n in NAMES]
        except ValueError:
            raise InputError(f"{path}, line {rows[0][0]}: the header must name the columns u1,v1,u2,v2 "
                             f"(found: {rows[0][1].strip()}).") from None
        n_fields = len(first)
        rows = rows[1:]
    if not rows:
        return np.zeros((0, 4))
    fields = [ln.split(",") for _, ln in rows]
    counts = np.fromiter((len(f) for f in fields), int, len(fields))
    bad = np.flatnonzero(counts != n_fields)
    if len(bad):
        k = int(bad[0])
        expected = f"the header has {n_fields} columns" if header else f"{n_fields} are expected (u1,v1,u2,v2)"
        raise InputError(f"{path}, line {rows[k][0]}: {counts[k]} value(s) where {expected}; every row needs one "
                         "value per column.")
    sel = [[f[c] for c in cols] for f in fields]
    try:
        data = np.array(sel, dtype=float).reshape(-1, 4)
    except ValueError:
        data = None
    if data is not None:
        inf = np.flatnonzero(np.isinf(data).any(axis=1))
        if len(inf) == 0:
            return data
        k = int(inf[0])
        name = NAMES[int(np.flatnonzero(np.isinf(data[k]))[0])]
        raise InputError(f"{path}, line {rows[k][0]}: {name} is infinite; pixel coordinates must be finite "
                         "(write nan for a missing one).")
    for (line, _), vals in zip(rows, sel):  # find the first bad value for the message
        for name, v in zip(NAMES, vals):
            if not _is_number(v.strip()):
                what = "empty" if not v.strip() else f"'{v.strip()}', not a number"
                raise InputError(f"{path}, line {line}: {name} is {what}; every pair needs four numbers "
                                 "u1,v1,u2,v2 in px (write nan for a missing one).")
    raise InputError(f"{path}: not a numeric CSV of u1,v1,u2,v2.")  # not reached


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
    n_nan_in = int(np.isnan(pairs).any(axis=1).sum()) if len(pairs) else 0
    summary = {"pairs": int(len(pairs)), "reconstructed": n_ok, "outside_volume": int(len(pairs) - n_ok - n_nan_in),
               "missing_input": n_nan_in,
               "seconds": round(dt, 4), "out": str(args.out), "calibration": str(args.calibration)}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"wrote {args.out}: {n_ok} of {len(pairs)} pairs reconstructed in {dt * 1000:.0f} ms"
              + (f"; {summary['outside_volume']} outside the calibrated volume (nan)" if summary["outside_volume"] else "")
              + (f"; {n_nan_in} with nan in the input (nan)" if n_nan_in else ""))
    return 0
