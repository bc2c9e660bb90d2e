"""bench roughness: paper 000's surface experiments repeated on the simulator.

1. Datum error on the noisy parabolic surface (paper Table 2 / Fig. 9: max 0.47 %), against a
   box (moving-average) datum of the same cut-off as the simple baseline.
2. Transmission of a sine of wavelength = cut-off (ISO: 50 %).
3. Agreement with surfalize (reference implementation) on simulated specimens, same cut-off.
4. Separability of the four comparison grades (Ra 6.3 / 25 / 100 / 800) by Sa, third moment,
   entropy, Tamura and DTC, segment by segment (paper Fig. 12).
5. Speed: 1000 x 1000 map, datum + parameters + DTC (bar 0.5 s), best of N.

``--write-grading PATH`` also calibrates the grading thresholds from reference specimens (seeds
distinct from the separability run) and writes the grading file; ``--spacing-mm DX`` and
``--spacing-y-mm DY`` choose the sampling grid it is calibrated for (default 0.05 mm square, the
default table). A non-square grid (e.g. 0.05 x 0.12 mm, the default cell's live passes) is
sampled from specimens generated at the common divisor of the two spacings (0.01 mm), taking every
k-th point: point sampling, as a profile sensor samples the surface. ``--calibrate-only`` skips
the experiments 1-5.
"""
from __future__ import annotations

import argparse
import math
import warnings
from datetime import date

import numpy as np

from bench._util import best_time, table
from core.sim.specimens import COMPARISON_GRADES, comparison_specimen, noisy_paraboloid
from core.surface.datum import gaussian_datum, transmission
from core.surface.dtc import dtc
from core.surface.heightmap import HeightMap
from core.surface.histogram import histogram_features, to_grey
from core.surface.params import areal_parameters
from core.surface.segments import segment_figures
from core.surface.tamura import tamura_coarseness

SPACING_MM = 0.05
SPECIMEN_MM = (10.0, 40.0)
SEGMENT_MM = 5.0
#: Which specimen stands for which weld grade in the default grading file.
LABEL_OF = {"Ra6.3": "smooth", "Ra25": "smooth", "Ra100": "rough", "Ra800": "very rough"}


def datum_experiment(noise: float, seed: int = 0) -> dict:
    hm, ideal = noisy_paraboloid(noise=noise, seed=seed)
    d = gaussian_datum(hm)
    my, mx = d.margin_px
    ref = ideal[my:-my, mx:-mx]
    rel = np.abs(d.datum.z_mm - ref) / np.abs(ref)
    # baseline: box datum (moving average over one cut-off) on the same area
    import cv2

    w = int(round(0.8 / hm.dx_mm)) | 1
    box = cv2.blur(hm.z_mm, (w, w), borderType=cv2.BORDER_REFLECT)[my:-my, mx:-mx]
    rel_box = np.abs(box - ref) / np.abs(ref)
    raw = np.abs(hm.z_mm[my:-my, mx:-mx] - ref) / np.abs(ref)
    return {"noise": noise, "max_rel_pct": 100 * float(rel.max()), "mean_rel_pct": 100 * float(rel.mean()),
            "box_max_rel_pct": 100 * float(rel_box.max()), "raw_max_rel_pct": 100 * float(raw.max())}


def surfalize_agreement(seed: int = 0) -> list[tuple]:
    from surfalize import Surface

    rows = []
    for g in ("Ra6.3", "Ra100"):
        s = comparison_specimen(g, size_mm=(12.0, 12.0), spacing_mm=0.02, seed=seed)
        hm = s.heightmap
        d = gaussian_datum(hm)
        mine = areal_parameters(d.roughness).as_um_dict()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            S = Surface(hm.z_mm * 1e3, hm.dx_mm * 1e3, hm.dy_mm * 1e3)
            F = np.asarray(S.filter("highpass", 800.0).data)
            my, mx = d.margin_px
            R = Surface(F[my:-my, mx:-mx], hm.dx_mm * 1e3, hm.dy_mm * 1e3)
            ref = {"Sa_um": R.Sa(), "Sq_um": R.Sq(), "Sz_um": R.Sz(), "Ssk": R.Ssk(), "Sku": R.Sku(),
                   "Sdq": R.Sdq(), "Sdr_percent": R.Sdr()}
        worst = max(abs(mine[k] - v) / abs(v) * 100 for k, v in ref.items() if k not in ("Ssk",))
        rows.append((g, mine["Sa_um"], ref["Sa_um"], mine["Sz_um"], ref["Sz_um"], worst))
    return rows


def base_spacing(spacing_mm: float, spacing_y_mm: float) -> tuple[float, int, int]:
    """(generation spacing, x step, y step): the largest spacing both are whole multiples of (um grid)."""
    ax, ay = int(round(spacing_mm * 1000)), int(round(spacing_y_mm * 1000))
    if abs(ax - spacing_mm * 1000) > 1e-6 or abs(ay - spacing_y_mm * 1000) > 1e-6 or ax <= 0 or ay <= 0:
        raise ValueError(f"spacings must be whole micrometres (got {spacing_mm}, {spacing_y_mm} mm)")
    b = math.gcd(ax, ay)
    if b < 5:
        raise ValueError(f"{spacing_mm} and {spacing_y_mm} mm have no common divisor of at least 5 um to sample from")
    return b / 1000.0, ax // b, ay // b


def sampled_specimen(grade: str, seed: int, spacing_mm: float = SPACING_MM, spacing_y_mm: float | None = None,
                     size_mm: tuple[float, float] = SPECIMEN_MM) -> HeightMap:
    """A comparison specimen as scanned on a ``spacing_mm`` (x) x ``spacing_y_mm`` (y) grid.

    Square grids are generated at that spacing directly (the default table's procedure); other
    grids are point-sampled from a specimen generated at the spacings' common divisor."""
    sy = spacing_mm if spacing_y_mm is None else spacing_y_mm
    if abs(sy - spacing_mm) < 1e-12:
        return comparison_specimen(grade, size_mm=size_mm, spacing_mm=spacing_mm, seed=seed).heightmap
    base, kx, ky = base_spacing(spacing_mm, sy)
    hm = comparison_specimen(grade, size_mm=size_mm, spacing_mm=base, seed=seed).heightmap
    return HeightMap(np.ascontiguousarray(hm.z_mm[::ky, ::kx]), spacing_mm, sy, meta=dict(hm.meta))


def specimen_features(grade: str, seed: int, spacing_mm: float = SPACING_MM,
                      spacing_y_mm: float | None = None) -> dict[str, list[float]]:
    """Per-segment Sa, third moment, entropy, Tamura and DTC of one scanned specimen."""
    hm = sampled_specimen(grade, seed, spacing_mm, spacing_y_mm)
    segs = segment_figures(hm, segment_mm=SEGMENT_MM, keep_maps=False)
    d = gaussian_datum(hm)
    out: dict[str, list[float]] = {"Sa_um": [], "third_moment": [], "entropy": [], "tamura": [], "dtc": []}
    r = d.roughness.z_mm
    for f in segs:
        r0 = f.rows[0] - d.margin_px[0]
        r1 = f.rows[1] - d.margin_px[0]
        area = r[max(r0, 0):max(r1, 0)]
        hf = histogram_features(to_grey(area))
        out["Sa_um"].append(f.Sa_um)
        out["dtc"].append(f.dtc)
        out["tamura"].append(f.tamura)
        out["third_moment"].append(hf.third_moment)
        out["entropy"].append(hf.entropy_bits)
    return out


def separability(values: dict[str, dict[str, list[float]]], feature: str) -> tuple[int, float]:
    """(number of adjacent grade pairs whose ranges overlap, worst gap / pooled spread)."""
    grades = [g.name for g in COMPARISON_GRADES]
    overlaps, worst = 0, math.inf
    for a, b in zip(grades[:-1], grades[1:]):
        va, vb = np.asarray(values[a][feature]), np.asarray(values[b][feature])
        lo, hi = (va, vb) if np.median(va) <= np.median(vb) else (vb, va)
        gap = float(hi.min() - lo.max())
        spread = float(np.std(np.concatenate([va - va.mean(), vb - vb.mean()]))) + 1e-12
        if gap <= 0:
            overlaps += 1
        worst = min(worst, gap / spread)
    return overlaps, worst


def calibrate_default(seeds=(101, 102, 103), spacing_mm: float = SPACING_MM, spacing_y_mm: float | None = None):
    """The grading table calibrated on comparison specimens scanned on the given grid (see sampled_specimen)."""
    from core.surface.grading import calibrate

    sy = spacing_mm if spacing_y_mm is None else spacing_y_mm
    dtc_v: dict[str, list[float]] = {}
    sa_v: dict[str, list[float]] = {}
    refs = {}
    for g in COMPARISON_GRADES:
        lab = LABEL_OF[g.name]
        for sd in seeds:
            f = specimen_features(g.name, sd, spacing_mm, sy)
            dtc_v.setdefault(lab, []).extend(f["dtc"])
            sa_v.setdefault(lab, []).extend(f["Sa_um"])
        refs[g.name] = {"label": lab, "ra_um": g.ra_um, "corr_mm": g.corr_mm, "seeds": list(seeds)}
    refs_all = {"source": "simulated comparison specimens (core.sim.specimens, bench roughness)",
                "specimen_mm": list(SPECIMEN_MM), "specimens": refs}
    if abs(sy - spacing_mm) >= 1e-12:
        base, kx, ky = base_spacing(spacing_mm, sy)
        refs_all["sampling"] = (f"generated at {base:g} mm, point-sampled every {kx} (x) and {ky} (y) points: "
                                f"{spacing_mm:g} mm x {sy:g} mm")
    return calibrate(dtc_v, sa_v, spacing_mm=spacing_mm, spacing_y_mm=sy, cutoff_mm=0.8, segment_mm=SEGMENT_MM,
                     references=refs_all, created=date.today().isoformat())


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench roughness")
    ap.add_argument("--seeds", type=int, default=3, help="specimens scanned per grade (different seeds)")
    ap.add_argument("--repeat", type=int, default=5, help="timing repetitions (best of N)")
    ap.add_argument("--write-grading", metavar="PATH", help="calibrate and write a grading file")
    ap.add_argument("--spacing-mm", type=float, default=SPACING_MM,
                    help="x spacing (across the weld) the grading file is calibrated for, mm")
    ap.add_argument("--spacing-y-mm", type=float, default=None,
                    help="y spacing (along the weld: the profile pitch), mm; default: --spacing-mm (square)")
    ap.add_argument("--calibrate-only", action="store_true", help="with --write-grading: skip experiments 1-5")
    args = ap.parse_args(argv)
    if args.calibrate_only and not args.write_grading:
        ap.error("--calibrate-only needs --write-grading")
    if args.calibrate_only:
        return _write_grading(args)

    print("1) Datum on the noisy parabolic surface (values 91.5..100, 10 x 10 mm, 0.02 mm)")
    rows = []
    for noise in (0.05, 0.2, 0.5):
        r = datum_experiment(noise)
        rows.append((noise, r["max_rel_pct"], r["mean_rel_pct"], r["box_max_rel_pct"], r["raw_max_rel_pct"],
                     r["box_max_rel_pct"] / max(r["max_rel_pct"], 1e-12)))
    print(table(rows, ("noise sigma", "Gauss max err %", "mean %", "box-datum max %", "raw max %", "box / Gauss")))
    print("   paper Table 2: max relative error 0.47 %\n")

    t = transmission(0.8, 0.02, 0.8)
    x = np.arange(2000) * 0.02
    sine = np.sin(2 * np.pi * x / 0.8)[None, :] * np.ones((200, 1))
    d = gaussian_datum(HeightMap(sine, 0.02, 0.02))
    amp = float(np.abs(d.datum.z_mm).max())
    print(f"2) Sine of wavelength = cut-off 0.8 mm: datum keeps {100 * amp:.2f} % of the amplitude "
          f"(filter transmission {100 * t:.2f} %; ISO: 50 %)\n")

    print("3) Agreement with surfalize (Gaussian high-pass 0.8 mm, same evaluation area)")
    print(table(surfalize_agreement(), ("specimen", "Sa ours um", "Sa surfalize", "Sz ours um", "Sz surfalize",
                                        "worst rel. diff %")))
    print("   bar: 1 % (Sz 3 %)\n")

    print(f"4) Separability of the four grades, {SEGMENT_MM:g} mm segments of {SPECIMEN_MM[0]:g} x {SPECIMEN_MM[1]:g} mm "
          f"specimens at {SPACING_MM} mm, {args.seeds} specimens per grade")
    vals: dict[str, dict[str, list[float]]] = {}
    for g in COMPARISON_GRADES:
        vals[g.name] = {}
        for sd in range(args.seeds):
            for k, v in specimen_features(g.name, sd).items():
                vals[g.name].setdefault(k, []).extend(v)
    feats = ("Sa_um", "third_moment", "entropy", "tamura", "dtc")
    rows = []
    for g in COMPARISON_GRADES:
        rows.append((g.name,) + tuple(f"{np.min(vals[g.name][f]):.4g}..{np.max(vals[g.name][f]):.4g}" for f in feats))
    print(table(rows, ("grade",) + feats))
    rows = []
    for f in feats:
        ov, worst = separability(vals, f)
        rows.append((f, ov, worst))
    print(table(rows, ("feature", "adjacent pairs overlapping", "worst gap / spread")))
    print("   paper Fig. 12: DTC separates all four grades; Sa fails on the smoother ones; third moment and\n"
          "   entropy fluctuate. Note: the simulated grades differ in lateral scale as well as in height, and\n"
          "   DTC is invariant to height scaling, so it separates them by texture size only.\n")

    print("5) Speed, 1000 x 1000 map (0.02 mm), best of", args.repeat, "(machine shared, timings under load)")
    s = comparison_specimen("Ra25", size_mm=(20.0, 20.0), spacing_mm=0.02, seed=5)
    hm = s.heightmap
    holder = {}

    def datum_only():
        holder["d"] = gaussian_datum(hm)

    def full():
        d = gaussian_datum(hm)
        areal_parameters(d.roughness)
        dtc(d.roughness.z_mm)

    t_d = best_time(datum_only, args.repeat)
    t_p = best_time(lambda: areal_parameters(holder["d"].roughness), args.repeat)
    t_dtc = best_time(lambda: dtc(holder["d"].roughness.z_mm), args.repeat)
    t_tam = best_time(lambda: tamura_coarseness(holder["d"].roughness.z_mm), args.repeat)
    t_all = best_time(full, args.repeat)
    print(table([("datum", t_d * 1e3), ("parameters", t_p * 1e3), ("DTC", t_dtc * 1e3), ("Tamura (not in bar)", t_tam * 1e3),
                 ("datum + parameters + DTC", t_all * 1e3)], ("step", "ms")))
    print(f"   bar: 500 ms -> {'PASS' if t_all <= 0.5 else 'FAIL'} ({t_all / 0.5:.2f} of the budget)")

    if args.write_grading:
        return _write_grading(args)
    return 0


def _write_grading(args) -> int:
    from core.errors import CalibrationError
    from core.surface.grading_file import save_grading

    try:
        tbl = calibrate_default(spacing_mm=args.spacing_mm, spacing_y_mm=args.spacing_y_mm)
    except CalibrationError as exc:
        print(f"\nNo grading file written: at {args.spacing_mm:g} x {args.spacing_y_mm or args.spacing_mm:g} mm {exc}")
        return 2
    save_grading(args.write_grading, tbl)
    print(f"\nGrading calibrated from reference specimens at {tbl.grid_text()} -> {args.write_grading}: labels "
          f"{tbl.labels}, DTC thresholds {[round(t, 1) for t in tbl.primary.thresholds]}")
    print(table([(lab, f"{lo:.1f}", f"{hi:.1f}") for lab, (lo, hi) in tbl.primary.ranges.items()],
                ("grade", "reference DTC min", "max")))
    return 0
