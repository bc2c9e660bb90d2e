"""bench stripe: sub-pixel stripe-centre accuracy, coverage, false points and speed.

Test bed: ``core.sim.laser_scenes.synthetic_stripe`` (analytic Gaussian stripe, exact centre per
column) at 1280x1024, stripe sigma 1.5-3 px, read noise 2-3 DN plus shot noise, multiplicative
speckle of contrast 0.05 / 0.1 / 0.2 (correlation ~1 px), two gaps without stripe. Compared in
the same run: Weldscope's detector (``extract_stripe``, default settings), a plain grey-centroid
baseline (``centroid_columns``) and a plain full-image Steger (``steger_full_image``).
Also: the coordinator's laser renderer on a flat plate (surface-fixed speckle), doubled lines,
saturation, and a chessboard with the line across it (light-plane single images: false points at
X-corners and printed edges). Bars (issue 4): RMS <= 0.03 px, coverage >= 99 %, false points
<= 1 %, <= 5 ms per 1280x1024 frame with the default settings (automatic kernel width), timed as
best-of-N wall time and best-of-N CPU time (the CPU time is less inflated by other load).

    python -m bench stripe [--quick] [--seed N]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from bench._util import best_time, table
from core.laser.stripe import (FLAG_DOUBLED, FLAG_SATURATED, StripeParams, centroid_columns, extract_stripe,
                               per_column, steger_full_image)
from core.sim.laser_scenes import synthetic_stripe

BAR_RMS_PX = 0.03
BAR_COVERAGE = 0.99
BAR_FALSE = 0.01
BAR_MS = 5.0
GAPS = ((180, 260), (900, 940))


def score(v_est: np.ndarray, v_true: np.ndarray) -> tuple[float, float, float]:
    """(RMS px over the visible columns found, coverage of visible columns, false-point fraction).

    A false point is one in a column without a stripe, or more than 1 px from the truth.
    """
    vis = np.isfinite(v_true)
    found = np.isfinite(v_est)
    err = v_est - v_true
    good = found & vis & (np.abs(err) <= 1.0)
    n_pts = int(found.sum())
    false = int((found & ~vis).sum() + (found & vis & (np.abs(err) > 1.0)).sum())
    rms = float(np.sqrt(np.mean(err[good] ** 2))) if good.any() else float("nan")
    return rms, float(good.sum() / max(vis.sum(), 1)), false / max(n_pts, 1)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench stripe")
    ap.add_argument("--quick", action="store_true", help="fewer configurations")
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)

    widths = (1.5, 3.0) if args.quick else (1.5, 2.0, 2.5, 3.0)
    noises = (3.0,) if args.quick else (2.0, 3.0)
    speckles = (0.05, 0.1) if args.quick else (0.05, 0.1, 0.2)
    rows = []
    worst = {"rms": 0.0, "cov": 1.0, "false": 0.0}
    for sp in speckles:
        for w in widths:
            for nz in noises:
                st = synthetic_stripe(rng=rng, sigma_px=w, read_noise_dn=nz, speckle=sp, amplitude_dn=200.0,
                                      background_dn=10.0, gaps=GAPS)
                ours = score(per_column(extract_stripe(st.image), 1280), st.v_true)
                cen = score(per_column(centroid_columns(st.image), 1280), st.v_true)
                full = score(per_column(steger_full_image(st.image), 1280), st.v_true)
                rows.append((sp, w, nz, ours[0], 100 * ours[1], 100 * ours[2], cen[0], 100 * cen[2], full[0], 100 * full[2]))
                if sp <= 0.05:
                    worst["rms"] = max(worst["rms"], ours[0])
                    worst["cov"] = min(worst["cov"], ours[1])
                    worst["false"] = max(worst["false"], ours[2])
    print("Stripe centre on analytic stripes (amplitude 200 DN, 1280x1024, 2 gaps):")
    print(table(rows, ("speckle", "sigma_px", "noise_DN", "ours_rms_px", "ours_cov_%", "ours_false_%",
                       "centroid_rms", "centroid_false_%", "fullSteger_rms", "fullSteger_false_%")))
    r = np.array([x[3] for x in rows])
    rc = np.array([x[6] for x in rows])
    rf = np.array([x[8] for x in rows])
    print(f"\nmedian RMS: ours {np.median(r):.4f} px, centroid {np.median(rc):.4f} px ({np.median(rc / r):.1f}x ours), "
          f"full-image Steger {np.median(rf):.4f} px ({np.median(rf / r):.1f}x ours)")

    # ------------------------------------------------------------ coordinator's renderer
    sim_rows = []
    try:
        sim_rows = _renderer_rows()
    except Exception as exc:  # noqa: BLE001 - the renderer belongs to another module; report, do not fail
        print(f"(laser renderer check skipped: {exc})")
    if sim_rows:
        print("\nCoordinator's laser renderer (core.sim.laser, profile sensor at 150 mm), per-column truth:")
        print(table(sim_rows, ("surface", "speckle_contrast", "ours_rms_px", "ours_cov_%", "centroid_rms", "fullSteger_rms")))

    # ------------------------------------------------------------ doubled / saturated
    st = synthetic_stripe(rng=rng, sigma_px=2.0, read_noise_dn=2.5, speckle=0.05, amplitude_dn=200.0,
                          reflection=(70.0, 0.5, 400, 800))
    p = extract_stripe(st.image)
    col = np.rint(p.u).astype(int)
    dbl = (p.flags & FLAG_DOUBLED) > 0
    in_r = (col >= 400) & (col < 800)
    pa = extract_stripe(st.image, StripeParams(all_points=True))
    near_refl = np.abs(pa.v - np.interp(pa.u, np.arange(1280), np.nan_to_num(st.reflection_v, nan=-1e9))) < 0.5
    print(f"\nDoubled line (reflection at 50 % in columns 400-799): flagged {100 * dbl[in_r].mean():.1f} % of those "
          f"columns, {100 * dbl[~in_r].mean():.2f} % elsewhere; all-points mode returns "
          f"{int(np.unique(np.rint(pa.u[near_refl])).size)} reflection columns of 400")
    st = synthetic_stripe(rng=rng, sigma_px=2.0, read_noise_dn=2.5, speckle=0.05, amplitude_dn=420.0)
    p = extract_stripe(st.image)
    rs = score(per_column(p, 1280), st.v_true)
    print(f"Saturated stripe (peak 2x full scale): {100 * np.mean((p.flags & FLAG_SATURATED) > 0):.1f} % flagged "
          f"saturated, RMS {rs[0]:.4f} px, coverage {100 * rs[1]:.1f} %")

    # ------------------------------------------------------------ board + line in one image
    board_rows = []
    if not args.quick:
        try:
            board_rows = _board_rows()
        except Exception as exc:  # noqa: BLE001 - the scene belongs to the simulator; report, do not fail
            print(f"(board check skipped: {exc})")
    if board_rows:
        print("\nChessboard + laser line in one image (scene light-plane, seed 0, 4 poses; laser-off images of the "
              "same poses), points against the exact projected line:")
        print(table(board_rows, ("method", "unflagged_pts", "false_>1px", "false_%", "points_on_laser_off_images")))

    # ------------------------------------------------------------ speed
    st = synthetic_stripe(rng=rng, sigma_px=2.0, read_noise_dn=2.5, speckle=0.1, amplitude_dn=200.0)
    img = st.image
    n_rep = 30
    t_ours, c_ours = best_time(lambda: extract_stripe(img), n_rep), best_cpu(lambda: extract_stripe(img), n_rep)
    p2 = StripeParams(sigma_px=2.0)
    t_fix, c_fix = best_time(lambda: extract_stripe(img, p2), n_rep), best_cpu(lambda: extract_stripe(img, p2), n_rep)
    t_cen, c_cen = best_time(lambda: centroid_columns(img), n_rep), best_cpu(lambda: centroid_columns(img), n_rep)
    t_full, c_full = best_time(lambda: steger_full_image(img), 3), best_cpu(lambda: steger_full_image(img), 3)
    print(f"\nTime per 1280x1024 uint8 frame: best of {n_rep} wall and best of {n_rep} CPU (process time, all threads); "
          "the machine is shared and loaded, so wall times are inflated and noisy:")
    print(table([("ours, default (auto sigma)", 1e3 * t_ours, 1e3 * c_ours, t_ours / t_cen, t_full / t_ours),
                 ("ours, sigma 2 px", 1e3 * t_fix, 1e3 * c_fix, t_fix / t_cen, t_full / t_fix),
                 ("grey centroid", 1e3 * t_cen, 1e3 * c_cen, 1.0, t_full / t_cen),
                 ("full-image Steger", 1e3 * t_full, 1e3 * c_full, t_full / t_cen, 1.0)],
                ("method", "wall_ms", "cpu_ms", "x centroid", "full Steger / this")))

    ok = worst["rms"] <= BAR_RMS_PX and worst["cov"] >= BAR_COVERAGE and worst["false"] <= BAR_FALSE
    print(f"\nBars at speckle 0.05: worst RMS {worst['rms']:.4f} px (bar {BAR_RMS_PX}), worst coverage "
          f"{100 * worst['cov']:.2f} % (bar {100 * BAR_COVERAGE:.0f}), worst false {100 * worst['false']:.2f} % "
          f"(bar {100 * BAR_FALSE:.0f}) -> {'PASS' if ok else 'FAIL'}; default settings: time {1e3 * t_ours:.2f} ms wall, "
          f"{1e3 * c_ours:.2f} ms CPU (bar {BAR_MS}) -> "
          f"{'PASS' if 1e3 * t_ours <= BAR_MS else ('FAIL on wall time (CPU within the bar: load?)' if 1e3 * c_ours <= BAR_MS else 'FAIL')}")
    return 0


def best_cpu(fn, repeat: int = 5) -> float:
    """Best CPU (process) time in seconds of ``repeat`` calls: less disturbed by other processes'
    load than wall time (it counts this process's threads only)."""
    best = float("inf")
    for _ in range(repeat):
        t = time.process_time()
        fn()
        best = min(best, time.process_time() - t)
    return best


def _board_rows() -> list[tuple]:
    """Single images of a chessboard with the laser line across it (the light-plane calibration's
    single-image layout): unflagged points more than 1 px from the exact line, for ours and the
    two baselines; and the points each finds on the laser-off images (X-corners, edges)."""
    from scipy.spatial import cKDTree

    from core.laser.plane import calibration_stripe_params
    from core.sim.laser_scenes import LightPlaneScene

    sc = LightPlaneScene(n_poses=4, seed=0)
    n, d = sc.light_plane
    stats = {m: [0, 0, 0] for m in ("ours", "grey centroid", "full-image Steger")}
    for k in range(4):
        off, on, t = sc.render_pair(k)
        T = np.array(t["T_cam_board"])
        m = T[:3, 2]
        dirn = np.cross(n, m)
        dirn /= np.linalg.norm(dirn)
        p0 = np.linalg.lstsq(np.vstack([n, m]), np.array([d, float(m @ T[:3, 3])]), rcond=None)[0]
        p0 = p0 + float((T[:3, 3] - p0) @ dirn) * dirn
        line = sc.camera.project(p0 + np.linspace(-40, 40, 20001)[:, None] * dirn)
        tree = cKDTree(line)
        params = calibration_stripe_params()
        for name, fn in (("ours", lambda im: extract_stripe(im, params)), ("grey centroid", centroid_columns),
                         ("full-image Steger", steger_full_image)):
            p = fn(on)
            dist, _ = tree.query(p.uv)
            ok = p.flags == 0
            stats[name][0] += int(ok.sum())
            stats[name][1] += int((ok & (dist > 1.0)).sum())
            stats[name][2] += len(fn(off))
    return [(name, a, b, 100.0 * b / max(a, 1), c) for name, (a, b, c) in stats.items()]


def _renderer_rows() -> list[tuple]:
    """The coordinator's renderer (core.sim.laser) through the profile sensor at 150 mm: a flat
    plate of uniform albedo (speckle only) and the textured ``plate()`` (albedo texture shifts
    the intensity centre of the stripe itself, for every method)."""
    from core.camera import invert_T
    from core.sim.laser import render_laser_view
    from core.sim.profile_sensor import ProfileSensorRig
    from core.sim.sensor import expose
    from core.sim.workpiece import HeightGrid, plate

    rig = ProfileSensorRig()
    flat = HeightGrid(np.zeros((400, 1200), np.float32), -30.0, -10.0, 0.05, description="uniform flat")
    textured = plate(width_mm=60.0, length_mm=20.0)
    T_ws = np.eye(4)
    T_ws[1, 3] = 5.0
    T_cam_work = rig.T_cam_sensor @ invert_T(T_ws)
    out_rows = []
    for name, work in (("uniform plate", flat), ("textured plate", textured)):
        for c in ((0.0, 0.1, 0.35) if name == "uniform plate" else (0.35,)):
            out = render_laser_view(rig.camera, T_cam_work, work, rig.laser_in(T_ws), speckle_contrast=c, seed=3)
            img = expose(out.radiance, np.random.default_rng(5), read_noise_dn=2.5, blur_sigma_px=0.6)
            vt = out.stripe_v_px
            o = score(per_column(extract_stripe(img), img.shape[1]), vt)
            ce = score(per_column(centroid_columns(img), img.shape[1]), vt)
            fu = score(per_column(steger_full_image(img), img.shape[1]), vt)
            out_rows.append((name, c, o[0], 100 * o[1], ce[0], fu[0]))
    return out_rows


if __name__ == "__main__":
    import sys

    sys.exit(main(sys.argv[1:]))
