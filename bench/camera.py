"""``python -m bench camera``: camera intrinsics on simulated sets with known K and distortion.

For each set (camera x views x noise): render the views (area-filtered renderer, lens
distortion, blur, shot + read noise, cluttered background), detect, and solve with
- **weldscope**: SB + adaptive cornerSubPix detections, ``calibrate_intrinsics`` (standard
  5-coefficient model, outlier rejection, std deviations, 5-fold held-out figure);
- **baseline**: plain ``cv2.calibrateCamera`` (default flags) on the *same* detections;
- **SB-accuracy**: plain ``cv2.calibrateCamera`` on ``findChessboardCornersSB(CALIB_CB_ACCURACY)``
  detections (what the issue suggested), to show the detection difference.

Printed per set: focal error (%), principal-point error (px), model error (px, max over the
image of the distance between true and estimated projections after aligning a small camera
rotation, which is what the pp / tangential / rotation trade-off leaves observable), RMS (px),
principal-point 1-sigma (px), solve time (s, best of 3) and detection time (ms, best of 5).

Bars (issue 3): focal <= 0.05 %, principal point <= 0.5 px, RMS <= 0.1 px on 1280x1024 sets of
15+ views; 25-view solve <= 3 s; one 1280x1024 detection <= 150 ms. Paper 000 uses Zhang's
method but reports no intrinsics accuracy; its figure is the end-to-end 3-D error (0.0688 mm).

Cameras: "wide" = 1280x1024, 5.2 um, 8 mm lens (f = 1538 px), distortion k1 -0.22; "paper" =
``CameraModel.paper_default()`` (25 mm lens, f = 4808 px, 15 deg field of view). With the
narrow paper lens the principal point is nearly interchangeable with the tangential
coefficients and a camera rotation, so its pp error is reported with its 1-sigma for honesty.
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
from core.sim.board import default_distance_range, random_board_poses, render_board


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


def make_set(cam: CameraModel, spec, n: int, sigma: float, blur: float, seed: int):
    rng = np.random.default_rng(seed)
    poses = random_board_poses(cam, spec, n, rng, tilt_deg=(15.0, 50.0),
                               distance_mm=default_distance_range(cam, spec, (0.55, 0.9)))
    imgs = []
    for T in poses:
        img, _ = render_board(cam, T, spec, rng=rng, read_noise_dn=sigma, blur_sigma_px=blur,
                              background="room", hand=True, light_gradient=0.3, light_angle_rad=rng.uniform(0, 6.28))
        imgs.append(img)
    return imgs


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


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench camera")
    ap.add_argument("--quick", action="store_true", help="one set per camera (15 views, 2 DN)")
    ap.add_argument("--cameras", default="wide,paper")
    args = ap.parse_args(argv)
    sets = [(15, 2.0, 0.8)] if args.quick else [(15, 1.0, 0.7), (15, 3.0, 1.0), (25, 1.0, 0.7), (25, 3.0, 1.0)]
    rows = []
    bars_ok = True
    paper_pp_ok = True
    det_times = []
    for cam_name in args.cameras.split(","):
        make_cam, target = CAMERAS[cam_name]
        cam = make_cam()
        spec = find_target(target)
        for si, (n, sigma, blur) in enumerate(sets):
            imgs = make_set(cam, spec, n, sigma, blur, seed=100 + si)
            dets = [detect_target(im, spec, name=f"v{k:02d}") for k, im in enumerate(imgs)]
            det_times.append(best_time(lambda: detect_target(imgs[0], spec), repeat=7))
            res = calibrate_intrinsics(dets, model="standard")
            t_solve = best_time(lambda: calibrate_intrinsics(dets, model="standard"), repeat=3)
            f_e, pp_e, m_e = _errors(cam, res.camera.K, res.camera.dist)
            pp_sd = float(np.hypot(res.std_intrinsics.get("cx", 0), res.std_intrinsics.get("cy", 0)))
            label = f"{cam_name} {n}v {sigma:g}DN b{blur:g}"
            rows.append((label, "weldscope", f_e, pp_e, pp_sd, m_e, res.rms_px,
                         res.holdout_rms_px if res.holdout_rms_px is not None else float("nan"), t_solve,
                         f"{sum(d.found for d in dets)}/{n}"))
            rms_b, Kb, db = plain_calibrate(dets, cam.size)
            t_b = best_time(lambda: plain_calibrate(dets, cam.size), repeat=3)
            fb, ppb, mb = _errors(cam, Kb, db)
            rows.append(("", "calibrateCamera", fb, ppb, float("nan"), mb, rms_b, float("nan"), t_b, ""))
            dets_acc = [detect_target(im, spec, refine="sb_accuracy") for im in imgs]
            if sum(d.found for d in dets_acc) >= 3:
                rms_a, Ka, da = plain_calibrate(dets_acc, cam.size)
                fa, ppa, ma = _errors(cam, Ka, da)
                rows.append(("", "SB-accuracy+cC", fa, ppa, float("nan"), ma, rms_a, float("nan"), float("nan"),
                             f"{sum(d.found for d in dets_acc)}/{n}"))
            ok = f_e <= 0.05 and res.rms_px <= 0.1 and (n < 25 or t_solve <= 3.0)
            pp_ok = pp_e <= 0.5
            if cam_name == "paper":
                paper_pp_ok &= pp_ok
            else:
                ok &= pp_ok
            bars_ok &= ok
            verdict = "meets the bars" if ok and pp_ok else (
                "meets the focal/RMS/time bars; pp bar (0.5 px) NOT met: with this lens the pp is only "
                f"determined to {pp_sd:.1f} px (1 sigma)" if ok else "MISSES the bars")
            print(f"{label}: focal {f_e:.4f} %, pp {pp_e:.3f} px (1-sigma {pp_sd:.2f}), RMS {res.rms_px:.4f} px, "
                  f"solve {t_solve:.2f} s -> {verdict}", flush=True)
    print()
    print(table(rows, ("set", "method", "focal err %", "pp err px", "pp 1-sigma px", "model err px", "RMS px",
                       "held-out px", "solve s", "views")))
    print()
    print(f"detection of one 1280x1024 view (SB + cornerSubPix): best {1000 * min(det_times):.0f} ms, "
          f"worst set {1000 * max(det_times):.0f} ms (bar 150 ms); timings best-of-N on a shared, loaded machine")
    print("bars: focal <= 0.05 %, pp <= 0.5 px, RMS <= 0.1 px, 25-view solve <= 3 s: "
          + ("met on every set" if bars_ok else "NOT all met")
          + ("" if paper_pp_ok or "paper" not in args.cameras else
             ", except the principal point of the 25 mm paper lens (see its 1-sigma: not identifiable to 0.5 px "
             "with 15-25 views, it trades off against p1/p2 and the board rotations; the model error column "
             "shows the projections still agree)"))
    return 0 if bars_ok else 1
