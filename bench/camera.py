"""``python -m bench camera``: camera intrinsics on simulated sets with known K and distortion.

For each set (camera x views x noise): render the views (area-filtered renderer, lens
distortion, blur, shot + read noise, cluttered background) at designed poses
(``core.sim.board.calibration_poses``: the board filling the field at several distances, tilted
20-55 deg about both image axes and the diagonals in turn), detect, and solve with
- **weldscope**: SB + cornerSubPix + point-symmetry refinement (``core.calib.corner_refine``),
  ``calibrate_intrinsics`` (standard 5-coefficient model, outlier rejection, std deviations,
  5-fold held-out figure);
- **calibrateCamera**: plain ``cv2.calibrateCamera`` (default flags) on the *same* detections;
- **subpix+cC** (the simple baseline): plain ``cv2.calibrateCamera`` on SB + cornerSubPix
  detections without the symmetry refinement;
- **SB-accuracy**: plain ``cv2.calibrateCamera`` on ``findChessboardCornersSB(CALIB_CB_ACCURACY)``
  detections (what the issue suggested), to show the detection difference.
The detection error against the renderer's exact corners (px rms) is printed per method, and
the views column counts the corners the weldscope detector kept (it drops disturbed ones).

Printed per set: focal error (%), principal-point error (px), model error (px, max over the
image of the distance between true and estimated projections after aligning a small camera
rotation, which is what the pp / tangential / rotation trade-off leaves observable), RMS (px),
principal-point 1-sigma (px), solve time (s, best of 3) and detection time (ms, best of 5).

Bars (issue 3): focal <= 0.05 %, principal point <= 0.5 px, RMS <= 0.1 px on 1280x1024 sets of
15+ views; 25-view solve <= 3 s; one 1280x1024 detection <= 150 ms. Paper 000 uses Zhang's
method but reports no intrinsics accuracy; its figure is the end-to-end 3-D error (0.0688 mm).

Cameras: "wide" = 1280x1024, 5.2 um, 8 mm lens (f = 1538 px), distortion k1 -0.22; "paper" =
``CameraModel.paper_default()`` (25 mm lens, f = 4808 px, 15 deg field of view). Every set
counts for the verdict; a set that misses a bar is printed as FAIL with the reason. With the
narrow paper lens the principal point is nearly interchangeable with the tangential
coefficients and a camera rotation, so its 1-sigma scales with the corner noise: with
cornerSubPix alone (0.034-0.043 px rms of pixel locking) it is 0.6-0.9 px and the 0.5 px bar
was missed; the symmetry refinement (0.007-0.013 px) brings it to 0.15-0.31 px. The solver's
own 1-sigma is printed next to the error; a PASS whose 2-sigma exceeds the bar says so.
One extra set ("random poses") repeats the 25-view paper set with the old random pose sampler
(tilt 15-50 deg, 55-90 % fill) to show what the pose design buys.
"""
from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from bench._util import best_time, table
from calibration_targets.spec import find_target
from core.calib.detect import detect_target
from core.calib.intrinsics import calibrate_intrinsics
from core.camera import CameraModel
from core.sim.board import calibration_poses, default_distance_range, random_board_poses, render_board


def wide_camera() -> CameraModel:
    return CameraModel.from_sensor(8.0, 5.2, (1280, 1024), dist=np.array([-0.22, 0.09, 0.0004, -0.0003, -0.02]),
                                   principal_offset_px=(6.5, -4.0), camera_id="sim-wide")


CAMERAS = {
    "wide": (wide_camera, "chessboard_12x9_15mm"),
    "paper": (CameraModel.paper_default, "chessboard_12x9_5mm"),
}


def model_error_px(true: CameraModel, est: CameraModel, n: int = 24) -> tuple[float, float]:
    """(max, max after rotation alignment) px distance between the true and estimated
    projections of the true rays through an n x n grid of pixels (image edges included)."""
    w, h = true.size
    uu, vv = np.meshgrid(np.linspace(0, w - 1, n), np.linspace(0, h - 1, n))
    uv = np.column_stack([uu.ravel(), vv.ravel()])
    rays = true.rays(uv)
    raw = float(np.linalg.norm(est.project(rays) - uv, axis=1).max())
    # Kabsch: rotation that maps the true rays onto the estimated model's rays of the same pixels.
    re = est.rays(uv)
    U, _, Vt = np.linalg.svd(re.T @ rays)
    D = np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    aligned = float(np.linalg.norm(est.project(rays @ R.T) - uv, axis=1).max())
    return raw, aligned


def make_set(cam: CameraModel, spec, n: int, sigma: float, blur: float, seed: int, design: str = "designed"):
    rng = np.random.default_rng(seed)
    if design == "designed":
        poses = calibration_poses(cam, spec, n, rng)
    else:  # the earlier sampler, for comparison
        poses = random_board_poses(cam, spec, n, rng, tilt_deg=(15.0, 50.0),
                                   distance_mm=default_distance_range(cam, spec, (0.55, 0.9)))
    imgs, truth = [], []
    for T in poses:
        img, tr = render_board(cam, T, spec, rng=rng, read_noise_dn=sigma, blur_sigma_px=blur,
                               background="room", hand=True, light_gradient=0.3, light_angle_rad=rng.uniform(0, 6.28))
        imgs.append(img)
        truth.append(tr["corners_px"])
    return imgs, truth


def detection_rms_px(dets, truth) -> float:
    """RMS (px) of detected minus exact corner positions over the found views."""
    sq = [((d.image_points - t[d.point_ids]) ** 2).sum(axis=1) for d, t in zip(dets, truth) if d.found]
    return float(np.sqrt(np.concatenate(sq).mean())) if sq else float("nan")


def _errors(true: CameraModel, K: np.ndarray, dist: np.ndarray) -> tuple[float, float, float]:
    est = CameraModel(K, dist, true.size)
    f_err = 100 * max(abs(K[0, 0] - true.fx) / true.fx, abs(K[1, 1] - true.fy) / true.fy)
    pp_err = float(np.hypot(K[0, 2] - true.K[0, 2], K[1, 2] - true.K[1, 2]))
    return f_err, pp_err, model_error_px(true, est)[1]


def plain_calibrate(dets, size):
    obj = [d.object_points.astype(np.float32) for d in dets if d.found]
    img = [d.image_points.astype(np.float32) for d in dets if d.found]
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, size, None, None)
    return rms, K, dist.ravel()


BAR_FOCAL_PCT, BAR_PP_PX, BAR_RMS_PX, BAR_SOLVE_S, BAR_DETECT_S = 0.05, 0.5, 0.1, 3.0, 0.150


def verdict(f_e: float, pp_e: float, pp_sd: float, rms: float, n: int, t_solve: float) -> list[str]:
    """Reasons a set misses the bars (empty: PASS)."""
    fails = []
    if not f_e <= BAR_FOCAL_PCT:
        fails.append(f"focal error {f_e:.4f} % > {BAR_FOCAL_PCT} %")
    if not pp_e <= BAR_PP_PX:
        why = f"principal point error {pp_e:.2f} px > {BAR_PP_PX} px"
        if 2 * pp_sd > BAR_PP_PX:
            why += (f" (the solver's own 1-sigma is {pp_sd:.2f} px, 2-sigma {2 * pp_sd:.2f} px > the bar: "
                    "these views do not identify the principal point to 0.5 px)")
        fails.append(why)
    if not rms <= BAR_RMS_PX:
        fails.append(f"RMS {rms:.3f} px > {BAR_RMS_PX} px")
    if n >= 25 and not t_solve <= BAR_SOLVE_S:
        fails.append(f"solve {t_solve:.2f} s > {BAR_SOLVE_S} s")
    return fails


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench camera")
    ap.add_argument("--quick", action="store_true", help="one set per camera (15 views, 2 DN)")
    ap.add_argument("--cameras", default="wide,paper")
    ap.add_argument("--no-compare", action="store_true", help="skip the random-poses comparison set")
    args = ap.parse_args(argv)
    sets = [(15, 2.0, 0.8, "designed")] if args.quick else \
        [(15, 1.0, 0.7, "designed"), (15, 3.0, 1.0, "designed"), (25, 1.0, 0.7, "designed"), (25, 3.0, 1.0, "designed")]
    rows = []
    failed_sets: list[str] = []
    det_times: list[float] = []
    det_sub_times: list[float] = []
    pp_summary = []
    for cam_name in args.cameras.split(","):
        make_cam, target = CAMERAS[cam_name]
        cam = make_cam()
        spec = find_target(target)
        cam_sets = list(sets)
        if cam_name == "paper" and not args.quick and not args.no_compare:
            cam_sets.append((25, 1.0, 0.7, "random"))
        for si, (n, sigma, blur, design) in enumerate(cam_sets):
            imgs, truth = make_set(cam, spec, n, sigma, blur, seed=100 + si % len(sets), design=design)
            dets = [detect_target(im, spec, name=f"v{k:02d}") for k, im in enumerate(imgs)]
            det_times.append(best_time(lambda: detect_target(imgs[0], spec), repeat=7))
            res = calibrate_intrinsics(dets, model="standard")
            t_solve = best_time(lambda: calibrate_intrinsics(dets, model="standard"), repeat=3)
            f_e, pp_e, m_e = _errors(cam, res.camera.K, res.camera.dist)
            pp_sd = float(np.hypot(res.std_intrinsics.get("cx", 0), res.std_intrinsics.get("cy", 0)))
            f_sd = 100 * res.std_intrinsics.get("fx", 0) / res.camera.K[0, 0]
            label = f"{cam_name} {n}v {sigma:g}DN b{blur:g}" + (" random poses" if design == "random" else "")
            rows.append((label, "weldscope", detection_rms_px(dets, truth), f_e, f_sd, pp_e, pp_sd, m_e, res.rms_px,
                         res.holdout_rms_px if res.holdout_rms_px is not None else float("nan"), t_solve,
                         f"{sum(d.found for d in dets)}/{n} ({sum(d.n_points for d in dets if d.found)}/"
                         f"{spec.n_points * sum(d.found for d in dets)} pts)"))
            rms_b, Kb, db = plain_calibrate(dets, cam.size)
            t_b = best_time(lambda: plain_calibrate(dets, cam.size), repeat=3)
            fb, ppb, mb = _errors(cam, Kb, db)
            rows.append(("", "calibrateCamera", detection_rms_px(dets, truth), fb, float("nan"), ppb, float("nan"), mb,
                         rms_b, float("nan"), t_b, ""))
            dets_sub = [detect_target(im, spec, refine="subpix") for im in imgs]
            det_sub_times.append(best_time(lambda: detect_target(imgs[0], spec, refine="subpix"), repeat=7))
            rms_s, Ks, ds = plain_calibrate(dets_sub, cam.size)
            fs, pps, ms = _errors(cam, Ks, ds)
            rows.append(("", "subpix+cC", detection_rms_px(dets_sub, truth), fs, float("nan"), pps, float("nan"), ms,
                         rms_s, float("nan"), float("nan"), f"{sum(d.found for d in dets_sub)}/{n}"))
            if design == "designed":
                dets_acc = [detect_target(im, spec, refine="sb_accuracy") for im in imgs]
                if sum(d.found for d in dets_acc) >= 3:
                    rms_a, Ka, da = plain_calibrate(dets_acc, cam.size)
                    fa, ppa, ma = _errors(cam, Ka, da)
                    rows.append(("", "SB-accuracy+cC", detection_rms_px(dets_acc, truth), fa, float("nan"), ppa,
                                 float("nan"), ma, rms_a, float("nan"), float("nan"),
                                 f"{sum(d.found for d in dets_acc)}/{n}"))
            fails = verdict(f_e, pp_e, pp_sd, res.rms_px, n, t_solve)
            if res.problems:
                fails.append("the solve was flagged implausible: " + res.problems[0])
            if design == "designed":
                pp_summary.append((label, pp_e, pp_sd))
                if fails:
                    failed_sets.append(label)
            luck = "" if fails or 2 * pp_sd <= BAR_PP_PX else (
                f" (the pp is inside the bar by chance: its 1-sigma is {pp_sd:.2f} px, 2-sigma {2 * pp_sd:.2f} px)")
            print(f"{label}: focal {f_e:.4f} % (1-sigma {f_sd:.4f} %), pp {pp_e:.3f} px (1-sigma {pp_sd:.2f}), "
                  f"RMS {res.rms_px:.4f} px, solve {t_solve:.2f} s -> "
                  + ("PASS" + luck if not fails else "FAIL: " + "; ".join(fails))
                  + (" [comparison only, not counted]" if design == "random" else ""), flush=True)
    print()
    print(table(rows, ("set", "method", "detect rms px", "focal err %", "focal 1-sigma %", "pp err px", "pp 1-sigma px", "model err px",
                       "RMS px", "held-out px", "solve s", "views")))
    print()
    det_ok = max(det_times) <= BAR_DETECT_S
    print(f"detection of one 1280x1024 view (SB + cornerSubPix + symmetry refinement): best "
          f"{1000 * min(det_times):.0f} ms, worst set {1000 * max(det_times):.0f} ms (bar {1000 * BAR_DETECT_S:.0f} ms) -> "
          f"{'PASS' if det_ok else 'FAIL'}; without the symmetry refinement {1000 * min(det_sub_times):.0f}-"
          f"{1000 * max(det_sub_times):.0f} ms; timings best-of-N on a shared machine")
    worst_sd = max((sd for lab, _e, sd in pp_summary if lab.startswith("paper")), default=None)
    if worst_sd is not None:
        best_sd = min(sd for lab, _e, sd in pp_summary if lab.startswith("paper"))
        print(f"principal point of the 25 mm paper lens (15 deg field): the solver's own 1-sigma is "
              f"{best_sd:.2f}-{worst_sd:.2f} px on these 15-25 view sets (2-sigma {2 * best_sd:.2f}-{2 * worst_sd:.2f} px "
              f"vs the {BAR_PP_PX} px bar); it scales with the corner noise (detect rms column), because the pp "
              "trades off against p1/p2 and the board rotations.")
    ok = not failed_sets and det_ok
    print(f"bars: focal <= {BAR_FOCAL_PCT} %, pp <= {BAR_PP_PX} px, RMS <= {BAR_RMS_PX} px, 25-view solve <= "
          f"{BAR_SOLVE_S:g} s, detection <= {1000 * BAR_DETECT_S:.0f} ms: "
          + ("PASS on every set" if ok else "FAIL on " + (", ".join(failed_sets) if failed_sets else "detection time")))
    return 0 if ok else 1
