"""``weldscope repair PROFILES.csv --out REPAIRED.csv [--method model|mmo]``.

Input CSV columns: ``profile,x_mm,z_mm,intensity`` (a header line; z_mm empty where the stripe was
lost, intensity still measured there; intensity empty where it was not measured or saturated;
an optional ``saturated`` column of 0/1 marks clipped intensities). Output: the same rows in the
same order with ``z_mm`` filled where repaired and a ``repaired`` column: 1 for a filled point,
0 for a measured one, empty when the point could not be repaired (its z_mm stays empty).
"""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from core.errors import InputError

REQUIRED = ("profile", "x_mm", "z_mm", "intensity")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "repair", help="Fill lost laser-stripe data of weld profiles (intensity model or MMO).",
        description="Repair lost stripe points of flatbed lap-weld profiles from the stripe intensity and the "
                    "weld cross-section model (paper 001), or by the morphological (MMO) baseline.")
    p.add_argument("profiles", metavar="PROFILES.csv", help="columns profile,x_mm,z_mm,intensity")
    p.add_argument("--out", required=True, metavar="REPAIRED.csv", help="output CSV (adds the repaired column)")
    p.add_argument("--method", choices=("model", "mmo"), default="model", help="model (default) or mmo")
    p.add_argument("--json", action="store_true", help="print a summary as JSON")
    p.set_defaults(func=run)


def _num(s: str, path: str, line: int, col: str) -> float:
    s = s.strip()
    if s == "" or s.lower() == "nan":
        return math.nan
    try:
        v = float(s)
    except ValueError:
        raise InputError(f"{path}, line {line}: {col} '{s}' is not a number.") from None
    if math.isinf(v):
        raise InputError(f"{path}, line {line}: {col} is '{s}', not a finite number; leave it empty where "
                         "there is no value.")
    return v


def read_profiles_csv(path: str | Path) -> dict:
    """Columns as arrays: profile (str), x_mm, z_mm, intensity, saturated (bool).

    Every row must have exactly as many fields as the header (an empty field is written as
    nothing between two commas): a truncated or over-long row is an error naming its line, never
    read as a lost point. Blank lines are skipped.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"profile file {p} does not exist.") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"profile file {p} cannot be read as text: {exc}.") from None
    rd = csv.reader(io.StringIO(text))
    header = None
    for header in rd:
        if any(c.strip() for c in header):
            break
    else:
        header = None
    if header is None:
        raise InputError(f"{p} is empty.")
    fields = [f.strip() for f in header]
    missing = [c for c in REQUIRED if c not in fields]
    if missing:
        raise InputError(f"{p} lacks the column(s) {', '.join(missing)}; the header must contain "
                         f"{','.join(REQUIRED)} (found: {','.join(fields)}).")
    col = {name: fields.index(name) for name in REQUIRED}
    i_sat = fields.index("saturated") if "saturated" in fields else None
    n_fields = len(fields)
    prof, xs, zs, ins, sat = [], [], [], [], []
    try:
        for row in rd:
            i = rd.line_num
            if not any(c.strip() for c in row):
                continue
            if len(row) != n_fields:
                raise InputError(
                    f"{p}, line {i}: {len(row)} field(s) but the header has {n_fields} ({','.join(fields)}); "
                    "the row is truncated or has extra fields. Every row needs all columns; leave a value "
                    "empty (nothing between the commas) where it is missing.")
            prof.append(row[col["profile"]].strip())
            x = _num(row[col["x_mm"]], str(p), i, "x_mm")
            if not math.isfinite(x):
                raise InputError(f"{p}, line {i}: x_mm is empty; every point needs its position across the weld.")
            xs.append(x)
            zs.append(_num(row[col["z_mm"]], str(p), i, "z_mm"))
            ins.append(_num(row[col["intensity"]], str(p), i, "intensity"))
            sat.append(i_sat is not None and row[i_sat].strip() in ("1", "true", "True"))
    except csv.Error as exc:
        raise InputError(f"{p}, line {rd.line_num}: not a valid CSV row ({exc}).") from None
    if not xs:
        raise InputError(f"{p} has a header but no points.")
    return {"profile": np.array(prof, dtype=object), "x_mm": np.array(xs), "z_mm": np.array(zs),
            "intensity": np.array(ins), "saturated": np.array(sat, bool)}


def repair_table(cols: dict, method: str = "model") -> tuple[np.ndarray, np.ndarray]:
    """(z filled, status) per input row, profile by profile (points sorted by x inside a profile)."""
    from core.laser.repair import LOST, repair_profile, repair_profile_mmo

    z_out = cols["z_mm"].copy()
    status = np.where(np.isfinite(z_out), 0, LOST).astype(np.int8)
    keys = cols["profile"]
    order = {}
    for i, k in enumerate(keys):
        order.setdefault(k, []).append(i)
    for k, rows in order.items():
        rows = np.array(rows)
        o = rows[np.argsort(cols["x_mm"][rows], kind="stable")]
        x = cols["x_mm"][o]
        if np.any(np.diff(x) <= 0):
            raise InputError(f"profile '{k}' has two points at the same x_mm; each point of a profile needs its own x.")
        if method == "model":
            r = repair_profile(x, cols["z_mm"][o], cols["intensity"][o], usable=~cols["saturated"][o])
        else:
            r = repair_profile_mmo(x, cols["z_mm"][o])
        z_out[o] = r.z_mm
        status[o] = r.status
    return z_out, status


def run(args) -> int:
    from core.io.atomic import write_text_atomic
    from core.laser.repair import MEASURED, REPAIRED

    cols = read_profiles_csv(args.profiles)
    z, st = repair_table(cols, args.method)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["profile", "x_mm", "z_mm", "intensity", "repaired"])
    for i in range(len(z)):
        rep = "1" if st[i] == REPAIRED else ("0" if st[i] == MEASURED else "")
        w.writerow([cols["profile"][i], repr(float(cols["x_mm"][i])),
                    "" if not np.isfinite(z[i]) else f"{z[i]:.6f}",
                    "" if not np.isfinite(cols["intensity"][i]) else repr(float(cols["intensity"][i])), rep])
    write_text_atomic(args.out, buf.getvalue())
    n_lost = int(np.count_nonzero(st != MEASURED))
    n_rep = int(np.count_nonzero(st == REPAIRED))
    summary = {"method": args.method, "points": int(len(z)), "profiles": int(len(set(cols["profile"]))),
               "lost": n_lost, "repaired": n_rep, "proportion": (n_rep / n_lost) if n_lost else 1.0, "out": str(args.out)}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{args.profiles}: {summary['profiles']} profiles, {n_lost} lost points, {n_rep} repaired "
              f"({100 * summary['proportion']:.1f} %, method {args.method}) -> {args.out}")
    return 0
