"""``python -m bench handeye``: hand-eye errors against simulator ground truth.

For each OpenCV method (Tsai, Park, Horaud, Andreff, Daniilidis) and the joint refinement:
rotation and translation error of T_flange_cam against the simulator's truth, at several robot
pose-noise levels, corner-noise levels and pose counts (mean and max over seeded trials), plus
the issue's bar case through the full image pipeline (rendered images, board detection).

The sweeps use the fast path (exact corner projections + Gaussian corner noise, no rendering:
``core.sim.hand_eye_scene.corner_observations``); the rendered rows check that the fast path's
0.05 px is what detection on the simulated images gives. Baseline: OpenCV's Park method (the
one that always ran on real data, FIELD_NOTES), as ratios refined / park.

Paper 000 names hand-eye calibration but reports no accuracy for it; the bar is the issue's:
12 poses, pose noise 0.1 mm / 0.02 deg, normal image noise -> rotation <= 0.05 deg,
translation <= 0.2 mm after refinement, better than every OpenCV method alone.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from bench._util import best_time, table
from core.calib.hand_eye import OPENCV_METHODS, BoardView, calibrate_hand_eye, transform_error
from core.sim.hand_eye_scene import corner_observations, make_hand_eye_scene

METHODS = list(OPENCV_METHODS) + ["refined"]
BAR_ROT_DEG, BAR_TRANS_MM = 0.05, 0.2


def _trial(seed: int, n_poses: int, pose_scale: float, corner_px: float):
    scene = make_hand_eye_scene(seed=seed, n_poses=n_poses, pose_noise_mm=0.1 * pose_scale, pose_noise_deg=0.02 * pose_scale)
    Tb, img, obj = corner_observations(scene, corner_px, np.random.default_rng([seed, 99]))
    res = calibrate_hand_eye(Tb, [BoardView(i, o) for i, o in zip(img, obj)], scene.camera,
                             pose_sigma_mm=0.1 * pose_scale, pose_sigma_deg=0.02 * pose_scale)
    out = {}
    for c in res.candidates:
        key = c.method.split()[0]
        out[key] = transform_error(c.T_X, scene.robot.T_flange_cam) if c.ok else (np.nan, np.nan)
    return out


def _sweep(trials: int, n_poses: int, pose_scale: float, corner_px: float) -> dict[str, np.ndarray]:
    errs: dict[str, list] = {m: [] for m in METHODS}
    for s in range(trials):
        e = _trial(1000 + s, n_poses, pose_scale, corner_px)
        for m in METHODS:
            errs[m].append(e.get(m, (np.nan, np.nan)))
    return {m: np.asarray(v, float) for m, v in errs.items()}


def _rows(label: str, errs: dict[str, np.ndarray]) -> list[tuple]:
    rows = []
    for m in METHODS:
        e = errs[m]
        ok = np.isfinite(e[:, 0])
        if not ok.any():
            rows.append((label, m, "-", "-", "-", "-", f"0/{len(e)}"))
            continue
        rows.append((label, m, float(np.mean(e[ok, 0])), float(np.max(e[ok, 0])), float(np.mean(e[ok, 1])),
                     float(np.max(e[ok, 1])), f"{ok.sum()}/{len(e)}"))
    return rows


def _rendered(seeds: list[int]) -> tuple[list[tuple], float, float]:
    from core.calib.detect import detect_target

    rows, corner_rms, t_det = [], [], 0.0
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
        res = calibrate_hand_eye(Tb, views, scene.camera)
        for c in res.candidates:
            if c.ok:
                r, t = transform_error(c.T_X, scene.robot.T_flange_cam)
                rows.append((f"rendered seed {seed}", c.method, r, t, c.residuals.rms_px, c.residuals.score))
    return rows, float(np.mean(corner_rms)), t_det / (len(seeds) * 12)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench handeye", description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=20, help="seeded trials per setting (default 20)")
    ap.add_argument("--rendered", type=int, default=2, help="seeds through the full image pipeline (default 2; 0 = skip)")
    ap.add_argument("--quick", action="store_true", help="fewer trials and settings")
    a = ap.parse_args(argv)
    trials = 12 if a.quick else a.trials
    header = ("setting", "method", "rot mean deg", "rot max deg", "trans mean mm", "trans max mm", "valid")

    print(f"hand-eye, eye-in-hand, simulated (trials per setting: {trials}); errors of T_flange_cam vs truth")
    print("paper 000: no hand-eye figure reported; issue bar: rot <= 0.05 deg, trans <= 0.2 mm at 12 poses, "
          "pose noise 0.1 mm / 0.02 deg, normal image noise\n")

    bar = _sweep(trials, 12, 1.0, 0.05)
    print("== bar case: 12 poses, pose noise 0.1 mm / 0.02 deg, corners 0.05 px")
    print(table(_rows("bar", bar), header))
    ref, park = bar["refined"], bar["park"]
    ok_bar = bool(np.nanmax(ref[:, 0]) <= BAR_ROT_DEG and np.nanmax(ref[:, 1]) <= BAR_TRANS_MM)
    better = all(np.nanmean(ref[:, 0]) < np.nanmean(bar[m][:, 0]) and np.nanmean(ref[:, 1]) < np.nanmean(bar[m][:, 1])
                 for m in OPENCV_METHODS if np.isfinite(bar[m][:, 0]).any())
    print(f"bar met in every trial (max rot {np.nanmax(ref[:, 0]):.4f} deg, max trans {np.nanmax(ref[:, 1]):.4f} mm): {ok_bar}")
    print(f"refined better than every OpenCV method (mean rot and trans): {better}")
    print(f"ratio refined / park (baseline): rot {np.nanmean(ref[:, 0]) / np.nanmean(park[:, 0]):.2f}, "
          f"trans {np.nanmean(ref[:, 1]) / np.nanmean(park[:, 1]):.2f}\n")

    settings = []
    pose_scales = (0.5, 2.0) if a.quick else (0.0, 0.5, 2.0, 4.0)
    corner_levels = (0.2,) if a.quick else (0.1, 0.2, 0.5)
    counts = (6, 20) if a.quick else (6, 9, 20, 30)
    settings += [(f"pose noise x{s:g}", 12, s, 0.05) for s in pose_scales]
    settings += [(f"corners {c:g} px", 12, 1.0, c) for c in corner_levels]
    settings += [(f"{n} poses", n, 1.0, 0.05) for n in counts]
    rows = []
    for label, n, s, c in settings:
        rows += _rows(label, _sweep(trials, n, s, c))
    print("== sweeps (pose noise xK = K * (0.1 mm, 0.02 deg); default corners 0.05 px, 12 poses)")
    print(table(rows, header))

    if a.rendered > 0:
        rrows, crms, tdet = _rendered(list(range(a.rendered)))
        print("\n== full image pipeline (rendered 1280x1024 images, board detection), bar case")
        print(f"detected corner rms vs truth: {crms:.3f} px; detection {tdet * 1000:.0f} ms per image")
        print(table(rrows, ("case", "method", "rot err deg", "trans err mm", "reproj rms px", "score")))

    scene = make_hand_eye_scene(seed=5)
    Tb, img, obj = corner_observations(scene, 0.05, np.random.default_rng(5))
    views = [BoardView(i, o) for i, o in zip(img, obj)]
    t_all = best_time(lambda: calibrate_hand_eye(Tb, views, scene.camera), 3)
    t_park = best_time(lambda: calibrate_hand_eye(Tb, views, scene.camera, methods=("park",)), 3)
    print(f"\nspeed (best of 3, machine under load): full solve, 12 poses, 5 methods + refinement {t_all * 1000:.0f} ms; "
          f"park + refinement {t_park * 1000:.0f} ms")
    return 0 if ok_bar and better else 1
