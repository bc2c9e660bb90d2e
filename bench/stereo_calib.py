"""``python -m bench stereo-calib``: preset dot-matrix stereo vs classical stereo, same simulated data.

The simulated "dot-planes" session (41 planes, -10 ... +10 mm, 0.5 mm steps, noisy colour
images of the 600x500 rig) is detected once; from the same indexed dots the bench builds

* the preset lookup (paper 002, Eq. 1-5; "vector" interpolation, the default),
* the preset lookup with the paper's literal Eq. 3-5 ("paper"),
* a simple baseline: the nearest plane only (minimum D_p of Eq. 2, no interpolation),
* the classical calibration (DLT + cv2.calibrateCamera + cv2.stereoCalibrate, 5 distortion
  coefficients) with cv2.triangulatePoints,

and reconstructs validation points inside the volume (simulator truth), noiseless and with
0.05 px pixel noise. Figures: mean/max 3-D error, max relative length error (lengths >= 5 mm)
vs the paper's < 0.6 %; 10,000 pairs triangulated (best of 5) vs the 0.5 s bar.
``--lens prism`` repeats it with a lens outside the 5-coefficient model (thin prism + tilted
sensor), ``--lens both`` runs both.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from bench._util import best_time, table

PAPER_MAX_REL_PCT = 0.6
BAR_MEAN_MM = 0.02
BAR_SPEED_S = 0.5


def nearest_plane(cal, uv_l, uv_r) -> np.ndarray:
    """Baseline: the plane with the smallest D_p (Eq. 2), midpoint of P' and P'' on it."""
    Pl = cal.map_to_planes(uv_l, "left")
    Pr = cal.map_to_planes(uv_r, "right")
    D = np.sqrt(((Pl - Pr) ** 2).sum(-1))
    D = np.where(np.isfinite(D), D, np.inf)
    p = np.argmin(D, axis=1)
    r = np.arange(len(p))
    mid = 0.5 * (Pl[r, p] + Pr[r, p])
    xyz = np.column_stack([mid[:, 0], cal.planes_y_mm[p], mid[:, 1]])
    xyz[~np.isfinite(D[r, p])] = np.nan
    return xyz


def run_lens(lens: str, n_planes: int, n_points: int, seed: int) -> list[str]:
    from core.calib.classical_stereo import calibrate_classical_stereo
    from core.calib.preset_stereo import calibrate_preset_stereo, error_summary
    from core.sim.dot_planes import DotPlanesScene
    from core.sim.stereo_rig import default_rig

    step = 20.0 / (n_planes - 1)
    scene = DotPlanesScene(rig=default_rig(lens=lens), step_mm=step, n_planes=n_planes, seed=seed)
    out = [f"\n--- lens model '{lens}', {n_planes} planes y = -10 ... +10 mm (step {step:g} mm) ---"]
    t0 = time.perf_counter()
    frames = [scene.render_plane(i) for i in range(n_planes)]
    t_render = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = calibrate_preset_stereo([f.image for f in frames], [f.right for f in frames], scene.planes_y_mm, scene.target)
    t_cal = time.perf_counter() - t0
    cal = res.calibration
    used = [r.plane for r in res.planes if r.status != "refused"]
    t0 = time.perf_counter()
    cl = calibrate_classical_stereo([scene.planes_y_mm[i] for i in used], [res.detections_left[i].plane_dots() for i in used],
                                    [res.detections_right[i].plane_dots() for i in used], scene.target.pitch_mm, cal.image_size)
    t_cl = time.perf_counter() - t0
    # dot centroid accuracy against the simulator truth
    errs = []
    for f, dl, dr in zip(frames, res.detections_left, res.detections_right):
        for side, d in (("left", dl), ("right", dr)):
            tr = {(int(a), int(b)): (u, v) for a, b, u, v in f.meta["truth"][f"dots_{side}"]}
            pdots = d.plane_dots()
            for (a, b), uv in zip(pdots.index, pdots.uv):
                if (int(a), int(b)) in tr:
                    errs.append(np.hypot(*(uv - np.asarray(tr[(int(a), int(b))]))))
    errs = np.asarray(errs)
    out.append(f"render {t_render:.1f} s, preset calibration (detect + index + build + validation) {t_cal:.1f} s, "
               f"classical {t_cl:.2f} s (reprojection RMS L/R/stereo {cl.rms_px['left']:.3f}/{cl.rms_px['right']:.3f}/"
               f"{cl.rms_px['stereo']:.3f} px)")
    out.append(f"planes used {len(used)}/{n_planes}; dot centroid error vs truth: mean {errs.mean():.4f} px, "
               f"max {errs.max():.4f} px over {len(errs)} dots")
    v = res.validation
    out.append(f"leave-one-plane-out (calibration's own dots, 1 mm gaps): mean {v['mean_abs_error_mm']:.4f} mm, "
               f"max {v['max_abs_error_mm']:.4f} mm, max rel {v['max_relative_error_pct']:.3f} %")
    rows = []
    for noise in (0.0, 0.05):
        xyz, ul, ur = scene.validation_points(n_points, seed=seed + 7, pixel_noise_px=noise)
        methods = {
            "preset (Eq.1-5, vector)": cal.triangulate(ul, ur),
            "preset (Eq.3-5 literal)": cal.triangulate_ex(ul, ur, interpolation="paper").xyz,
            "nearest plane (baseline)": nearest_plane(cal, ul, ur),
            "classical (cv2 stereo)": cl.triangulate(ul, ur),
        }
        base = error_summary(methods["nearest plane (baseline)"], xyz)["mean_abs_error_mm"]
        for name, est in methods.items():
            s = error_summary(est, xyz)
            rows.append((f"{noise:.2f}", name, f"{s['n_reconstructed']}/{s['n_points']}", s["mean_abs_error_mm"],
                         s["max_abs_error_mm"], s["max_relative_error_pct"], base / s["mean_abs_error_mm"]))
    out.append(table(rows, ("px noise", "method", "points", "mean err mm", "max err mm", "max rel %", "x better than baseline")))
    bars = [r for r in rows if r[0] == "0.00" and r[1].startswith("preset (Eq.1-5")][0]
    out.append(f"bars (noiseless pairs): max rel {bars[5]:.3f} % vs paper < {PAPER_MAX_REL_PCT} % "
               f"[{'PASS' if bars[5] < PAPER_MAX_REL_PCT else 'FAIL'}], mean {bars[3]:.4f} mm vs <= {BAR_MEAN_MM} mm "
               f"[{'PASS' if bars[3] <= BAR_MEAN_MM else 'FAIL'}]")
    xyz, ul, ur = scene.validation_points(10000, seed=seed + 11)
    t_win = best_time(lambda: cal.triangulate(ul, ur), 5)
    t_all = best_time(lambda: cal.triangulate_ex(ul, ur, search="all"), 1)
    t_cls = best_time(lambda: cl.triangulate(ul, ur), 5)
    same = np.allclose(cal.triangulate(ul, ur), cal.triangulate_ex(ul, ur, search="all").xyz, equal_nan=True)
    out.append(table([("preset, window search (default)", t_win, t_all / t_win),
                      ("preset, all 41 planes (paper's loop)", t_all, 1.0),
                      ("classical triangulatePoints", t_cls, t_all / t_cls)],
                     ("10,000 pairs", "seconds (best of 5)", "x faster than all-plane search")))
    out.append(f"speed bar: {t_win:.3f} s <= {BAR_SPEED_S} s [{'PASS' if t_win <= BAR_SPEED_S else 'FAIL'}]; "
               f"window and all-plane search give identical points: {same}")
    return out


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench stereo-calib", description=__doc__.splitlines()[0])
    ap.add_argument("--lens", choices=("brown", "prism", "both"), default="both")
    ap.add_argument("--planes", type=int, default=41)
    ap.add_argument("--points", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    print("Preset dot-matrix stereo (paper 002 sec. 3) vs classical stereo, simulated 600x500 rig "
          "(timings on a shared, loaded machine)")
    for lens in (("brown", "prism") if args.lens == "both" else (args.lens,)):
        for line in run_lens(lens, args.planes, args.points, args.seed):
            print(line, flush=True)
    return 0
