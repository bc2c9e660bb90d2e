"""bench plane: light-plane calibration accuracy on simulated board poses, and the real photos.

Simulated: scene "light-plane" (paper camera 1280x1024, 5.2 um, 25 mm lens, laser sheet at 45 deg,
150 mm; 9x6 x 3 mm chessboard; speckle, noise, blur), laser-off/laser-on pairs and single images.
The plane is fitted from stripes found by Weldscope's detector and, in the same run, by a plain
grey-centroid and a plain full-image Steger (same poses, same robust fit). Errors against the
simulator's exact plane: the fitted plane's error along the camera rays (at the calibration
points and over the whole image), the normal angle, and the measured points' distance to the true
plane; beside the fit residual, which alone can look better than the plane is. Bar (issue 4):
fit RMS <= 0.02 mm. Real: the six laser_on_chessboard photos with their repository's intrinsics.

    python -m bench plane [--poses N] [--seeds N]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from bench._util import table
from core.errors import CalibrationError
from core.laser.plane import calibration_stripe_params, fit_light_plane, observe_pose, observe_view, pattern_region_mm
from core.laser.stripe import centroid_columns, extract_stripe, steger_full_image

BAR_RMS_MM = 0.02
REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "laser_on_chessboard"


def _angle(a, b) -> float:
    return float(np.degrees(np.arccos(min(1.0, abs(float(np.dot(a, b)))))))


def _baseline_obs(sc, off, on, name, method):
    """Observation with a baseline stripe method (pair mode, same pose solver and board region)."""
    from core.calib.detect import detect_target
    from core.laser.plane import stripe_image_for

    det = detect_target(off, sc.spec)
    img = stripe_image_for(off, on)
    orient = extract_stripe(img, calibration_stripe_params()).orientation
    work = img if orient == "horizontal" else np.ascontiguousarray(img.T)
    pts = centroid_columns(work) if method == "centroid" else steger_full_image(work)
    uv = pts.uv if orient == "horizontal" else pts.uv[:, ::-1]
    return observe_pose(sc.camera, name, det.image_points, det.object_points, pattern_region_mm(sc.spec), uv)


def simulated(n_poses: int, seeds: int) -> list[tuple]:
    from core.sim.laser_scenes import LightPlaneScene

    rows = []
    for seed in range(seeds):
        sc = LightPlaneScene(n_poses=n_poses, seed=seed)
        views = [sc.render_pair(k) for k in range(n_poses)]
        n, d = sc.light_plane
        for method in ("ours (pairs)", "ours (single images)", "centroid (pairs)", "full Steger (pairs)"):
            t0 = time.perf_counter()
            obs = []
            for k, (off, on, _t) in enumerate(views):
                try:
                    if method.startswith("ours"):
                        obs.append(observe_view(sc.camera, sc.spec, on, off if "pairs" in method else None, name=f"p{k}")[0])
                    else:
                        obs.append(_baseline_obs(sc, off, on, f"p{k}", method.split()[0]))
                except CalibrationError:
                    pass
            try:
                fit = fit_light_plane(obs)
            except CalibrationError as exc:
                rows.append((seed, method, len(obs), "fail", "", "", "", "", str(exc)[:40]))
                continue
            dt = (time.perf_counter() - t0) / n_poses
            pts = fit.points
            true_rms = float(np.sqrt(np.mean((pts @ n - d) ** 2)))
            # the fitted plane's own error, where it is used: along the camera's rays, the distance
            # between the points where a ray meets the fitted and the true plane (a profile point's
            # error from the calibration), at the calibration points and over the whole image
            err_pts = _plane_error_mm(fit.plane, n, d, pts[fit.inliers])
            err_img = _plane_error_mm(fit.plane, n, d, _image_rays(sc.camera))
            rows.append((seed, method, len(fit.per_pose), fit.rms_mm, fit.max_mm,
                         float(np.sqrt(np.mean(err_pts ** 2))), float(np.sqrt(np.mean(err_img ** 2))),
                         float(err_img.max()), true_rms, _angle(fit.plane.normal, n), f"{1e3 * dt:.0f} ms/view"))
    return rows


def _image_rays(camera, n: int = 33) -> np.ndarray:
    """Rays (unit, camera frame) through an n x n grid of pixels over the whole image."""
    us, vs = np.meshgrid(np.linspace(0, camera.width - 1, n), np.linspace(0, camera.height - 1, n))
    return camera.rays(np.column_stack([us.ravel(), vs.ravel()]))


def _plane_error_mm(plane, n_true: np.ndarray, d_true: float, rays_or_points: np.ndarray) -> np.ndarray:
    """|X_fit - X_true| (mm) along the rays through ``rays_or_points`` (directions or points)."""
    r = np.asarray(rays_or_points, float)
    r = r / np.linalg.norm(r, axis=1, keepdims=True)
    x_fit = r * (plane.distance_mm / (r @ plane.normal))[:, None]
    x_true = r * (d_true / (r @ n_true))[:, None]
    return np.linalg.norm(x_fit - x_true, axis=1)


def real() -> list[tuple]:
    from calibration_targets.spec import find_target
    from core.calib.detect import read_image
    from core.camera import CameraModel

    if not REAL.exists():
        return []
    cam = CameraModel(np.array([[514.41, 0, 329.84], [0, 685.93, 237.71], [0, 0, 1]]),
                      [-0.3504, 0.1584, 0.000735, -0.000231, 0.0], (640, 480), "real")
    spec = find_target("chessboard_6x8_40mm")
    obs = [observe_view(cam, spec, read_image(p), None, name=p.stem)[0] for p in sorted(REAL.glob("*.jpg"))]
    fit = fit_light_plane(obs)
    out = [(p["name"], p["n_inliers"], p["n_points"], p["rms_mm"], p["max_mm"]) for p in fit.per_pose]
    out.append(("all", fit.n_inliers, fit.n_points, fit.rms_mm, fit.max_mm))
    print(f"\nReal photos: plane normal {np.round(fit.plane.normal, 5)}, distance {fit.plane.distance_mm:.2f} mm, "
          f"triangulation {fit.triangulation_deg:.1f} deg, board depth {np.median([o.T_cam_board[2, 3] for o in obs]):.0f} mm, "
          f"{np.median([o.mm_per_px for o in obs]):.2f} mm/px")
    return out


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench plane")
    ap.add_argument("--poses", type=int, default=8)
    ap.add_argument("--seeds", type=int, default=2)
    args = ap.parse_args(argv)
    rows = simulated(args.poses, args.seeds)
    print("Light plane on simulated poses (paper camera, 45 deg, 150 mm); errors against the exact plane:")
    print(table(rows, ("seed", "stripes", "poses", "fit_rms_mm", "fit_max_mm", "plane_err_rms_at_pts_mm",
                       "plane_err_rms_image_mm", "plane_err_max_image_mm", "pts_to_true_rms_mm", "normal_err_deg",
                       "time")))
    print("fit_rms/max: residuals of the inliers to the fitted plane (what the file reports); plane_err: the fitted\n"
          "plane against the simulator's true plane along the camera rays (at the calibration points; over a 33 x 33\n"
          "pixel grid of the whole image); pts_to_true: every measured point (outliers included) to the true plane.")
    ours = [r for r in rows if str(r[1]).startswith("ours") and r[3] != "fail"]
    worst = max(r[3] for r in ours) if ours else float("nan")
    worst_err = max(r[6] for r in ours) if ours else float("nan")
    print(f"\nBar: fit RMS <= {BAR_RMS_MM} mm -> worst of ours {worst:.4f} mm: {'PASS' if worst <= BAR_RMS_MM else 'FAIL'}; "
          f"the plane's own error over the image (RMS vs the true plane) is at most {worst_err:.4f} mm"
          f" ({'within' if worst_err <= BAR_RMS_MM else 'ABOVE'} {BAR_RMS_MM} mm)")
    rr = real()
    if rr:
        print(table(rr, ("pose", "inliers", "points", "rms_mm", "max_mm")))
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main(sys.argv[1:]))
