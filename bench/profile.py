"""bench profile: paper 000's Table 1 repeated on the simulated standard concave workpiece.

Scene "concave": circular-arc grooves of widths 3, 5, 7, 9, 11, 13, 15 mm (depth = width / 4)
scanned by the paper camera (1280x1024, 5.2 um, 25 mm) with the laser sheet at 45 deg, 150 mm
(speckle contrast 0.35, read noise 2 DN, blur 0.6 px). Twelve profiles per groove (the paper's
12 scans), each measured independently: stripe -> rays -> plane -> sensor-frame profile ->
top line + circle fit -> chord width. The light plane is the one calibrated by ``bench plane``'s
procedure on the "light-plane" scene (8 poses, pairs), so its error is included; the run with
the exact plane is shown beside it. Baselines in the same run: plain grey centroid and plain
full-image Steger stripes through the same reconstruction. Paper: max error 0.0688 mm; bar
(issue 4): max error <= 0.03 mm.

    python -m bench profile [--frames N] [--quick]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from bench._util import best_time, table
from core.laser.plane import LightPlane, fit_light_plane, observe_view
from core.laser.profile import measure_grooves, nearest_groove, reconstruct_profile
from core.laser.stripe import centroid_columns, extract_stripe, steger_full_image

PAPER_MAX_MM = 0.0688
BAR_MAX_MM = 0.03


def calibrated_plane(n_poses: int = 8, seed: int = 0) -> LightPlane:
    from core.sim.laser_scenes import LightPlaneScene

    sc = LightPlaneScene(n_poses=n_poses, seed=seed)
    obs = []
    for k in range(n_poses):
        off, on, _t = sc.render_pair(k)
        obs.append(observe_view(sc.camera, sc.spec, on, off, name=f"p{k}")[0])
    fit = fit_light_plane(obs)
    print(f"light plane calibrated on {n_poses} simulated poses: RMS {fit.rms_mm:.4f} mm, max {fit.max_mm:.4f} mm")
    return fit.plane


def width_of(camera, plane, stripe_points) -> float:
    prof = reconstruct_profile(camera, plane, stripe_points)
    g = nearest_groove(measure_grooves(prof.x_mm, prof.z_mm), 0.0)
    return float("nan") if g is None else g.width_mm


def main(argv: list[str]) -> int:
    from core.sim.laser_scenes import ConcaveScene

    ap = argparse.ArgumentParser(prog="bench profile")
    ap.add_argument("--frames", type=int, default=12, help="profiles per groove (paper: 12)")
    ap.add_argument("--quick", action="store_true", help="4 profiles per groove, no full-image Steger")
    args = ap.parse_args(argv)
    nf = 4 if args.quick else args.frames
    sc = ConcaveScene(frames_per_groove=nf, seed=1)
    widths = sc.work.widths_mm
    n_true, d_true = sc.rig.light_plane_cam()
    planes = {"calibrated plane": calibrated_plane(), "exact plane": LightPlane(n_true, d_true)}
    methods = {"ours": lambda img: extract_stripe(img),
               "centroid": lambda img: centroid_columns(img)}
    if not args.quick:
        methods["full Steger"] = lambda img: steger_full_image(img)
    err = {(pn, m): np.full((nf, len(widths)), np.nan) for pn in planes for m in methods}
    t_stripe = {m: [] for m in methods}
    t_profile = []
    for g in range(len(widths)):
        for j in range(nf):
            fr = sc.render(g * nf + j)
            W = fr.meta["truth"]["width_mm"]
            for m, fn in methods.items():
                t0 = time.perf_counter()
                st = fn(fr.image)
                t_stripe[m].append(time.perf_counter() - t0)
                for pn, pl in planes.items():
                    if m == "ours" and pn == "calibrated plane" and j == 0:
                        t_profile.append(best_time(lambda: width_of(sc.camera, pl, st), 3))
                    err[(pn, m)][j, g] = width_of(sc.camera, pl, st) - W
    # ---- paper-style table: |error| per scan and width (ours, calibrated plane)
    e = np.abs(err[("calibrated plane", "ours")])
    rows = [(j + 1, *[float(v) for v in e[j]]) for j in range(nf)]
    print("\n|Error| (mm) of the groove widths, Weldscope, calibrated plane (paper Table 1 layout):")
    print(table(rows, ("scan", *[f"{w:g}mm" for w in widths])))
    print("\nMax |error| (mm) per method, with the paper's 0.0688 mm:")
    summary = []
    for (pn, m), a in err.items():
        fin = np.isfinite(a)
        summary.append((m, pn, float(np.nanmax(np.abs(a))) if fin.any() else float("nan"),
                        float(np.sqrt(np.nanmean(a**2))) if fin.any() else float("nan"),
                        float(np.nanmean(a)) if fin.any() else float("nan"), f"{int(fin.sum())}/{a.size}"))
    print(table(summary, ("stripes", "plane", "max_abs_mm", "rms_mm", "mean_mm", "measured")))
    ours_max = summary[0][2]
    print(f"\nours (calibrated plane): max error {ours_max:.4f} mm = {ours_max / PAPER_MAX_MM:.2f} x paper's "
          f"{PAPER_MAX_MM} mm; bar {BAR_MAX_MM} mm -> {'PASS' if ours_max <= BAR_MAX_MM else 'FAIL'}")
    print("\nTime per 1280x1024 profile (best of N; machine shared):")
    print(table([(m, 1e3 * float(np.min(v)), 1e3 * float(np.median(v))) for m, v in t_stripe.items()]
                + [("reconstruction + groove fit", 1e3 * float(np.min(t_profile)), 1e3 * float(np.median(t_profile)))],
                ("step", "best_ms", "median_ms")))
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main(sys.argv[1:]))
