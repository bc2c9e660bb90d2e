"""``python -m bench handeye``: hand-eye errors against simulator ground truth, compared honestly.

For each OpenCV method (Tsai, Park, Horaud, Andreff, Daniilidis) and the joint refinement:
rotation and translation error of T_flange_cam against the simulator's truth over seeded trials
(mean, RMS, max), at several robot pose-noise levels, corner-noise levels and pose counts, plus
the issue's bar case through the full image pipeline (rendered images, board detection).

How the comparison is made honest:
- the errors of different methods on the same trial are strongly correlated, so means over a
  few trials say little: every row also gives the refinement's **per-trial win rate** against
  that method (the share of trials where the refined error is lower) with a two-sided sign-test
  p-value, for rotation and translation separately;
- the **Cramer-Rao bound** (``hand_eye.cramer_rao_bound``: the RMS error no unbiased estimator
  can beat under the simulated noise) is printed for each setting, and the refinement's
  efficiency = bound / refined RMS (1 = nothing left to gain under this noise model);
- the **rendered cases** are listed one by one (method errors per case, which method won), not
  only averaged;
- a row with the robot's pose noise 4x what the refinement assumes shows the effect of a wrong
  noise setting.

The sweeps use the fast path (exact corner projections + Gaussian corner noise, no rendering:
``core.sim.hand_eye_scene.corner_observations``); the rendered rows check that on detected
corners. Baseline: OpenCV's Park method (the one that always ran on real data, FIELD_NOTES).

Paper 000 names hand-eye calibration but reports no accuracy for it; the bar is the issue's:
12 poses, pose noise 0.1 mm / 0.02 deg, normal image noise -> rotation <= 0.05 deg,
translation <= 0.2 mm after refinement, better than every OpenCV method alone.
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np
from scipy.stats import binomtest

from bench._util import best_time, table
from core.calib.hand_eye import OPENCV_METHODS, BoardView, calibrate_hand_eye, cramer_rao_bound, transform_error
from core.sim.hand_eye_scene import corner_observations, make_hand_eye_scene

METHODS = list(OPENCV_METHODS) + ["refined"]
BAR_ROT_DEG, BAR_TRANS_MM = 0.05, 0.2
NO_LIMIT = 1e9  # the bench reads every candidate: no acceptance tolerance


def _trial(seed: int, n_poses: int, pose_scale: float, corner_px: float, model_scale: float | None = None):
    """Errors (rot deg, trans mm) per method for one seeded trial, and the CRLB (rot, trans) RMS."""
    scene = make_hand_eye_scene(seed=seed, n_poses=n_poses, pose_noise_mm=0.1 * pose_scale,
                                pose_noise_deg=0.02 * pose_scale)
    Tb, img, obj = corner_observations(scene, corner_px, np.random.default_rng([seed, 99]))
    views = [BoardView(i, o) for i, o in zip(img, obj)]
    ms = pose_scale if model_scale is None else model_scale
    res = calibrate_hand_eye(Tb, views, scene.camera, pose_sigma_mm=0.1 * ms, pose_sigma_deg=0.02 * ms,
                             image_sigma_px=max(corner_px, 0.02), max_uncertainty_mm=NO_LIMIT,
                             max_uncertainty_deg=NO_LIMIT)
    out = {}
    for c in res.candidates:
        key = c.method.split()[0]
        out[key] = transform_error(c.T_X, scene.robot.T_flange_cam) if c.ok else (np.nan, np.nan)
    crlb = cramer_rao_bound(scene.T_true, views, scene.camera, scene.robot.T_flange_cam, scene.T_base_board,
                            image_sigma_px=max(corner_px, 1e-3), pose_sigma_mm=max(0.1 * pose_scale, 1e-4),
                            pose_sigma_deg=max(0.02 * pose_scale, 2e-5))
    return out, (crlb.rotation_deg, crlb.position_mm)


def _sweep(trials: int, n_poses: int, pose_scale: float, corner_px: float, model_scale: float | None = None):
    errs: dict[str, list] = {m: [] for m in METHODS}
    crlb = []
    for s in range(trials):
        e, b = _trial(1000 + s, n_poses, pose_scale, corner_px, model_scale)
        crlb.append(b)
        for m in METHODS:
            errs[m].append(e.get(m, (np.nan, np.nan)))
    return {m: np.asarray(v, float) for m, v in errs.items()}, np.asarray(crlb, float)


def _rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")


def _wins(ref: np.ndarray, other: np.ndarray) -> tuple[int, int, float]:
    """(trials where refined < other, trials compared, two-sided sign-test p); a failed method loses."""
    ok = np.isfinite(ref)
    r, o = ref[ok], np.where(np.isfinite(other[ok]), other[ok], np.inf)
    n = int(len(r))
    k = int(np.sum(r < o))
    p = float(binomtest(k, n, 0.5).pvalue) if n else float("nan")
    return k, n, p


def _win_text(k: int, n: int, p: float) -> str:
    return f"{k}/{n} p={p:.2g}" if n else "-"


def _rows(label: str, errs: dict[str, np.ndarray], crlb: np.ndarray) -> list[tuple]:
    rows = []
    ref = errs["refined"]
    for m in METHODS:
        e = errs[m]
        ok = np.isfinite(e[:, 0])
        if not ok.any():
            rows.append((label, m, "-", "-", "-", "-", "-", "-", f"0/{len(e)}", "-", "-"))
            continue
        wr = _win_text(*_wins(ref[:, 0], e[:, 0])) if m != "refined" else "-"
        wt = _win_text(*_wins(ref[:, 1], e[:, 1])) if m != "refined" else "-"
        rows.append((label, m, float(np.mean(e[ok, 0])), _rms(e[:, 0]), float(np.max(e[ok, 0])), float(np.mean(e[ok, 1])),
                     _rms(e[:, 1]), float(np.max(e[ok, 1])), f"{ok.sum()}/{len(e)}", wr, wt))
    b_rot, b_tr = _rms(crlb[:, 0]), _rms(crlb[:, 1])
    rows.append((label, "CRLB (bound)", "-", b_rot, "-", "-", b_tr, "-", "-",
                 f"eff {b_rot / _rms(ref[:, 0]):.2f}", f"eff {b_tr / _rms(ref[:, 1]):.2f}"))
    return rows


HEADER = ("setting", "method", "rot mean deg", "rot rms", "rot max", "trans mean mm", "trans rms", "trans max", "valid",
          "refined wins rot", "refined wins trans")


def _verdict(errs: dict[str, np.ndarray]) -> tuple[bool, list[str]]:
    """Refined better than each OpenCV method: lower RMS and more than half the trials won (p < 0.05)."""
    ref = errs["refined"]
    lines, all_better = [], True
    for m in OPENCV_METHODS:
        e = errs[m]
        if not np.isfinite(e[:, 0]).any():
            lines.append(f"  vs {m:10s}: failed in every trial")
            continue
        parts = []
        for j, (what, unit) in enumerate((("rotation", "deg"), ("translation", "mm"))):
            k, n, p = _wins(ref[:, j], e[:, j])
            rr, ro = _rms(ref[:, j]), _rms(e[:, j])
            sig = k > n / 2 and p < 0.05
            better = rr < ro and sig
            all_better &= better
            parts.append(f"{what} RMS {rr:.4g} vs {ro:.4g} {unit}, wins {k}/{n} ({100 * k / max(1, n):.0f} %, p={p:.2g})"
                         + ("" if better else ("  <- not significantly better" if rr < ro else "  <- NOT better")))
        lines.append(f"  vs {m:10s}: " + "; ".join(parts))
    return all_better, lines


def _rendered(seeds: list[int]) -> tuple[list[tuple], dict[str, list[int]], float, float]:
    from core.calib.detect import detect_target

    rows, corner_rms, t_det = [], [], 0.0
    wins: dict[str, list[int]] = {m: [0, 0, 0] for m in OPENCV_METHODS}  # [rot wins, trans wins, cases]
    all_errs: dict[str, list] = {m: [] for m in METHODS}
    for seed in seeds:
        scene = make_hand_eye_scene(seed=seed)
        Tb, views = [], []
        for k in range(scene.n_poses):
            fr = scene.capture(k)
            t0 = time.perf_counter()
            d = detect_target(fr.image, scene.spec)
            t_det += time.perf_counter() - t0
            tr = np.asarray(fr.meta["truth"]["corners_px"])
            corner_rms.append(float(np.sqrt(((d.image_points - tr) ** 2).sum(axis=1).mean())))
            Tb.append(np.asarray(fr.meta["T_base_flange"]))
            views.append(BoardView(d.image_points, d.object_points, f"pose {k + 1}"))
        res = calibrate_hand_eye(Tb, views, scene.camera, max_uncertainty_mm=NO_LIMIT, max_uncertainty_deg=NO_LIMIT)
        errs = {c.method.split()[0]: transform_error(c.T_X, scene.robot.T_flange_cam) for c in res.candidates if c.ok}
        for m in METHODS:
            all_errs[m].append(errs.get(m, (np.nan, np.nan)))
        best_rot = min(errs, key=lambda m: errs[m][0])
        best_tr = min(errs, key=lambda m: errs[m][1])
        for c in res.candidates:
            key = c.method.split()[0]
            if key in errs:
                r, t = errs[key]
                mark = ("best rot" if key == best_rot else "") + (" best trans" if key == best_tr else "")
                rows.append((f"rendered seed {seed}", c.method, r, t, c.residuals.rms_px, c.residuals.score, mark.strip()))
            else:
                rows.append((f"rendered seed {seed}", c.method, "-", "-", "-", "-", "failed"))
        for m in OPENCV_METHODS:
            wins[m][2] += 1
            if m not in errs or errs["refined"][0] < errs[m][0]:
                wins[m][0] += 1
            if m not in errs or errs["refined"][1] < errs[m][1]:
                wins[m][1] += 1
    rms = {m: (_rms(np.asarray(v)[:, 0]), _rms(np.asarray(v)[:, 1])) for m, v in all_errs.items()}
    return rows, wins, rms, float(np.mean(corner_rms)), t_det / (len(seeds) * 12)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench handeye", description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=60, help="seeded trials for the bar case (default 60)")
    ap.add_argument("--sweep-trials", type=int, default=30, help="seeded trials per sweep setting (default 30)")
    ap.add_argument("--rendered", type=int, default=8, help="seeds through the full image pipeline (default 8; 0 = skip)")
    ap.add_argument("--quick", action="store_true", help="fewer trials and settings")
    a = ap.parse_args(argv)
    trials = 16 if a.quick else a.trials
    sweep_trials = 10 if a.quick else a.sweep_trials
    rendered = min(a.rendered, 2) if a.quick else a.rendered

    print(f"hand-eye, eye-in-hand, simulated; errors of T_flange_cam vs truth (bar case: {trials} trials, sweeps: "
          f"{sweep_trials} per setting). 'refined wins' = trials where the refinement's error is lower than that "
          "method's, with the two-sided sign-test p; CRLB = Cramer-Rao bound (RMS), eff = CRLB / refined RMS "
          f"(an RMS over N trials of 3-D errors has a sampling error of about 1/sqrt(6N): "
          f"+-{100 / math.sqrt(6 * trials):.0f} % for the bar case, +-{100 / math.sqrt(6 * sweep_trials):.0f} % for the "
          "sweeps, so eff slightly above 1 is sampling noise).")
    print("paper 000: no hand-eye figure reported; issue bar: rot <= 0.05 deg, trans <= 0.2 mm at 12 poses, "
          "pose noise 0.1 mm / 0.02 deg, normal image noise\n")

    t0 = time.perf_counter()
    bar, crlb = _sweep(trials, 12, 1.0, 0.05)
    print("== bar case: 12 poses, pose noise 0.1 mm / 0.02 deg, corners 0.05 px")
    print(table(_rows("bar", bar, crlb), HEADER))
    ref, park = bar["refined"], bar["park"]
    ok_bar = bool(np.nanmax(ref[:, 0]) <= BAR_ROT_DEG and np.nanmax(ref[:, 1]) <= BAR_TRANS_MM)
    print(f"bar met in every trial (max rot {np.nanmax(ref[:, 0]):.4f} deg, max trans {np.nanmax(ref[:, 1]):.4f} mm): {ok_bar}")
    better, lines = _verdict(bar)
    print("refined vs each OpenCV method (better = lower RMS AND wins > 50 % of the trials at p < 0.05):")
    print("\n".join(lines))
    print(f"refined better than every OpenCV method, by that test: {better}")
    print(f"ratio refined / park RMS (baseline): rot {_rms(ref[:, 0]) / _rms(park[:, 0]):.2f}, "
          f"trans {_rms(ref[:, 1]) / _rms(park[:, 1]):.2f}; refined efficiency vs the bound: rot "
          f"{_rms(crlb[:, 0]) / _rms(ref[:, 0]):.2f}, trans {_rms(crlb[:, 1]) / _rms(ref[:, 1]):.2f}\n")

    settings = []
    pose_scales = (0.5, 4.0) if a.quick else (0.0, 0.5, 2.0, 4.0)
    corner_levels = (0.2,) if a.quick else (0.1, 0.2, 0.5)
    counts = (6, 20) if a.quick else (6, 9, 20, 30)
    settings += [(f"pose noise x{s:g}", 12, s, 0.05, None) for s in pose_scales]
    settings += [(f"corners {c:g} px", 12, 1.0, c, None) for c in corner_levels]
    settings += [(f"{n} poses", n, 1.0, 0.05, None) for n in counts]
    settings += [("pose x4, model x1", 12, 4.0, 0.05, 1.0)]
    rows = []
    for label, n, s, c, ms in settings:
        errs, cb = _sweep(sweep_trials, n, s, c, ms)
        rows += _rows(label, errs, cb)
    print("== sweeps (pose noise xK = K * (0.1 mm, 0.02 deg); default corners 0.05 px, 12 poses; "
          "'model x1': the refinement assumes 0.1 mm / 0.02 deg while the robot has 4x that)")
    print(table(rows, HEADER))
    print(f"(fast-path trials took {time.perf_counter() - t0:.0f} s)")

    if rendered > 0:
        rrows, wins, rrms, crms, tdet = _rendered(list(range(rendered)))
        print(f"\n== full image pipeline (rendered 1280x1024 images, board detection), bar case, {rendered} seeds")
        print(f"detected corner rms vs truth: {crms:.3f} px; detection {tdet * 1000:.0f} ms per image")
        print(table(rrows, ("case", "method", "rot err deg", "trans err mm", "reproj rms px", "score", "winner")))
        print("refined lower error than the method, rendered cases (rot / trans): " + "; ".join(
            f"{m} {w[0]}/{w[2]} / {w[1]}/{w[2]}" for m, w in wins.items()))
        print("RMS over the rendered cases (rot deg / trans mm): " + "; ".join(
            f"{m} {r:.4f} / {t:.3f}" for m, (r, t) in rrms.items()) + f"; CRLB of the bar case {_rms(crlb[:, 0]):.4f} / "
            f"{_rms(crlb[:, 1]):.3f}")
        print(f"(with {rendered} rendered cases a win count is noisy (+-{100 / math.sqrt(rendered) / 2:.0f} % at 1 sigma); "
              "the win rates over the fast-path trials above are the statistically meaningful comparison)")

    scene = make_hand_eye_scene(seed=5)
    Tb, img, obj = corner_observations(scene, 0.05, np.random.default_rng(5))
    views = [BoardView(i, o) for i, o in zip(img, obj)]
    t_all = best_time(lambda: calibrate_hand_eye(Tb, views, scene.camera), 3)
    t_park = best_time(lambda: calibrate_hand_eye(Tb, views, scene.camera, methods=("park",)), 3)
    print(f"\nspeed (best of 3, machine under load): full solve, 12 poses, 5 methods + refinement + uncertainty "
          f"{t_all * 1000:.0f} ms; park + refinement {t_park * 1000:.0f} ms")
    rms_better = all(_rms(ref[:, j]) <= _rms(bar[m][:, j]) for m in OPENCV_METHODS for j in (0, 1)
                     if np.isfinite(bar[m][:, 0]).any())
    return 0 if ok_bar and rms_better and math.isfinite(_rms(ref[:, 0])) else 1
