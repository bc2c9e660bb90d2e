"""bench repair: paper 001's repair experiment repeated on simulated flatbed lap welds.

For stripe loss of 20 / 30 / 40 % (ambient-light patches, glints, speckle; paper 001 Fig. 1)
on several simulated welds: the proportion of lost points repaired and the mean error of the
repaired heights against the simulator's true surface, for
- the intensity-model repair (paper 001; k from all measured points, the default),
- the same with k from the feature points C and B only (the paper's choice),
- the cross-section model alone (no intensity: the arc/plate model's height), as an ablation,
- MMO (morphological closing, the paper's baseline).
Paper: 64 % repaired vs 21 % for MMO (its Table 1 prints the two rows swapped; its text and
conclusion say 64 % for the method), accuracy 0.2 mm on the standard block, 0.5 mm on welds.
Speed: time per profile (bar 1 ms), best of N.
"""
from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from bench._util import best_time, table
from core.laser.repair import (MEASURED, REPAIRED, RepairGeometry, RepairParams, fit_lap_weld_model, repair_profile,
                               repair_scan)
from core.sim.specimens import lap_weld_scan


def _score(z_rep: np.ndarray, status: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    lost = status != MEASURED
    rep = status == REPAIRED
    prop = rep.sum() / max(lost.sum(), 1)
    err = np.abs(z_rep - truth)[rep]
    return float(prop), float(err.mean()) if err.size else float("nan"), float(np.percentile(err, 95)) if err.size else float("nan")


def model_only(scan, params: RepairParams) -> tuple[np.ndarray, np.ndarray]:
    """Ablation: fill each lost point with the fitted cross-section model's height (no intensity)."""
    z = scan.z_mm.copy()
    st = np.where(np.isfinite(z), MEASURED, 2).astype(np.int8)
    for p in range(z.shape[0]):
        m = fit_lap_weld_model(scan.x_mm, scan.z_mm[p], params)
        if m is None:
            continue
        zm, _ = m.z_and_slope(scan.x_mm)
        lost = ~np.isfinite(scan.z_mm[p])
        toe = m.toe_zone(scan.x_mm, params.toe_band_mm, params.widen_toe_zone)
        fill = lost & ~toe & np.isfinite(zm)
        z[p, fill] = zm[fill]
        st[p, fill] = REPAIRED
    return z, st


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench repair")
    ap.add_argument("--welds", type=int, default=4, help="simulated welds per loss level")
    ap.add_argument("--profiles", type=int, default=150, help="profiles per weld")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)

    rows = []
    totals: dict[str, list] = {}
    for loss in (0.2, 0.3, 0.4):
        acc: dict[str, list] = {}
        for seed in range(args.welds):
            sc = lap_weld_scan(n_profiles=args.profiles, loss_target=loss, seed=1000 + seed)
            geo = RepairGeometry(**dataclasses.asdict(sc.geometry))
            truth = sc.truth.z_mm
            usable = ~sc.saturated
            r = repair_scan(sc.x_mm, sc.z_mm, sc.intensity, usable=usable, geometry=geo)
            acc.setdefault("model (k from all points)", []).append(_score(r.z_mm, r.status, truth))
            rf = repair_scan(sc.x_mm, sc.z_mm, sc.intensity, usable=usable, geometry=geo,
                             params=RepairParams(k_source="features"))
            acc.setdefault("model (k from C and B)", []).append(_score(rf.z_mm, rf.status, truth))
            zo, so = model_only(sc, RepairParams())
            acc.setdefault("cross-section model only", []).append(_score(zo, so, truth))
            m = repair_scan(sc.x_mm, sc.z_mm, method="mmo")
            acc.setdefault("MMO (closing, 7 px)", []).append(_score(m.z_mm, m.status, truth))
            acc.setdefault("_lost", []).append((float(np.mean(~np.isfinite(sc.z_mm))), 0.0, 0.0))
        lost_share = np.mean([a[0] for a in acc.pop("_lost")])
        for name, v in acc.items():
            a = np.array(v)
            rows.append((f"{100 * lost_share:.0f} %", name, 100 * a[:, 0].mean(), 100 * a[:, 0].min(), a[:, 1].mean(),
                         a[:, 2].mean()))
            totals.setdefault(name, []).extend(v)
    print(f"Repair of lost stripe data on simulated flatbed lap welds ({args.welds} welds x {args.profiles} profiles per "
          f"loss level, 0.05 mm stripe sampling)")
    print(table(rows, ("stripe lost", "method", "repaired %", "worst weld %", "mean error mm", "p95 error mm")))
    ours = np.array(totals["model (k from all points)"])
    mmo = np.array(totals["MMO (closing, 7 px)"])
    print(f"\nAll loss levels: model {100 * ours[:, 0].mean():.1f} % repaired, mean error {ours[:, 1].mean():.3f} mm; "
          f"MMO {100 * mmo[:, 0].mean():.1f} % ({ours[:, 0].mean() / max(mmo[:, 0].mean(), 1e-9):.1f} x fewer)")
    print("Paper 001: 64 % vs MMO 21 %; accuracy 0.2 mm (standard block), 0.5 mm / 92 % (welds).")
    print("Bar: >= 64 % repaired, mean error <= 0.2 mm at 20-40 % loss.")

    sc = lap_weld_scan(n_profiles=100, loss_target=0.3, seed=7)
    geo = RepairGeometry(**dataclasses.asdict(sc.geometry))

    def run_model():
        for p in range(100):
            repair_profile(sc.x_mm, sc.z_mm[p], sc.intensity[p], usable=~sc.saturated[p], geometry=geo)

    def run_mmo():
        repair_scan(sc.x_mm, sc.z_mm, method="mmo")

    tm = best_time(run_model, args.repeat) / 100
    tb = best_time(run_mmo, args.repeat) / 100
    print(f"\nSpeed ({sc.x_mm.size} points per profile, 30 % lost; machine shared, timings under load): "
          f"model {tm * 1e3:.3f} ms/profile, MMO {tb * 1e3:.3f} ms/profile ({tm / tb:.1f} x MMO); bar 1 ms -> "
          f"{'PASS' if tm <= 1e-3 else 'FAIL'}")
    return 0
