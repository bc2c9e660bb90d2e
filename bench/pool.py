"""``python -m bench pool``: weld-pool reconstruction against paper 002 on simulated pairs.

Prints, per pair and in total:
* the time of every stage and of the whole pair, both as WALL time and as CPU time (process
  time of all threads; each the best of ``--repeat`` runs), against the paper's 12.5-20 s for
  its improved RANSAC alone (the bar: <= 0.2 s and >= 60x), with the ratios from both. The bar
  is meant for wall time on an otherwise idle machine; on a loaded machine the wall time
  measures the other programs' load, so the verdict uses the CPU time of all threads, which
  bounds the idle-machine wall time from above (the two per-image threads can only overlap);
* tracer-particle heights (section 7.2): the reconstructed surface at each tracer and, as in the
  paper's Table 4, the three nearest matched points, against the simulator's truth (bar:
  <= 0.05 mm and <= 4 %; paper 0.07 mm / 6 %), plus the whole surface against the truth;
* the paper's Table 3 repeated: for the putative matches of every pair, the traditional RANSAC
  and the improved RANSAC (pre-processing Eq. 20-23 + pre-test Eq. 24-26), for the paper's
  homography model and for the fundamental matrix, with OpenCV's USAC estimators beside them;
  inliers, inlier rate, precision/recall against the truth, time;
* width / length / depth / centre against the truth (and their error ranges), the share of
  cloud points (xyz.csv) off the true surface by more than 0.05 mm, and the baseline without
  the guided stage.

Options: --pairs N (default 8, like Table 3), --repeat R, --supersample S, --seed,
--calibration FILE (a preset calibration; default: the ideal projections of the dot target,
``core.sim.weld_pool.ideal_preset_calibration``), --product-calibration (render the 41 dot
planes and calibrate them with the dot detector: the product path, slower).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from bench._util import best_time, table

PAPER_RANSAC_S = (12.54, 20.40)      # Table 3, improved RANSAC time per pair
PAPER_TRAD_S = (43.77, 55.55)        # Table 3, traditional RANSAC
PAPER_RATE = (11.98, 17.78)          # Table 3, improved inlier rate (%)
PAPER_TRACER = (0.07, 6.0)           # section 7.2: max abs error (mm), max relative error (%)
BAR_PAIR_S = 0.2                     # issue 9: a whole pair <= 0.2 s ...
BAR_RATIO = 60.0                     # ... and >= 60x the paper's improved RANSAC alone
STAGES = ("warp", "preprocess", "detect", "describe", "match", "ransac", "guided", "triangulate", "surface")
STAGE_HEAD = ("warp", "preproc", "detect", "describe", "match", "ransac", "guided", "triang", "surface")


def _args(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="bench pool")
    ap.add_argument("--pairs", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--supersample", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--calibration")
    ap.add_argument("--product-calibration", action="store_true")
    return ap.parse_args(argv)


def product_calibration(rig, supersample: int = 1):
    """Render the dot-target planes with the rig and calibrate them (the product path)."""
    from core.calib.preset_stereo import calibrate_preset_stereo
    from core.sim.dot_planes import DotPlanesScene

    sc = DotPlanesScene(rig=rig, supersample=supersample)
    L, R = [], []
    for p in range(sc.n_planes):
        f = sc.render_plane(p)
        L.append(f.image)
        R.append(f.right)
    return calibrate_preset_stereo(L, R, list(sc.planes_y_mm), validate=False).calibration


def _correct_matches(rig, scene, index: int, uv_l: np.ndarray, uv_r: np.ndarray) -> np.ndarray:
    """Ground truth of putative matches: the true rays meet (< 0.03 mm) on the true surface (< 0.1 mm)."""
    from core.stereo.triangulate import RigTriangulator

    t = RigTriangulator(rig).triangulate(uv_l, uv_r)
    with np.errstate(invalid="ignore"):
        on = np.abs(t.xyz[:, 2] - scene.height(t.xyz[:, 0], t.xyz[:, 1], index)) < 0.1
        return t.valid & (t.residual_mm < 0.03) & on


def main(argv: list[str]) -> int:
    args = _args(argv)
    from core.calib.preset_stereo import PresetStereoCalibration
    from core.stereo.pipeline import PoolConfig, PoolReconstructor
    from core.stereo.ransac import improved_ransac, opencv_ransac, pretested_ransac
    from core.stereo.triangulate import PresetTriangulator
    from core.sim.weld_pool import WeldPoolScene, ideal_preset_calibration

    scene = WeldPoolScene(seed=args.seed, supersample=args.supersample)
    t0 = time.perf_counter()
    if args.calibration:
        cal, cal_name = PresetStereoCalibration.load(args.calibration), args.calibration
    elif args.product_calibration:
        cal, cal_name = product_calibration(scene.rig), "rendered dot planes + dot detector (product path)"
    else:
        cal, cal_name = ideal_preset_calibration(scene.rig), "ideal dot projections"
    print(f"calibration: {cal_name} ({time.perf_counter() - t0:.1f} s); rig {scene.rig.name}; "
          f"{args.pairs} simulated pairs at supersample {args.supersample}")
    print(f"NOTE: the machine is shared (2 cores, other agents running); wall and CPU times are each the best of "
          f"{args.repeat} runs.\n")
    tri = PresetTriangulator(cal, cal_name)
    rec = PoolReconstructor(tri)
    base = PoolReconstructor(tri, PoolConfig(guided=False))
    frames = [scene.render(int(i)) for i in np.linspace(0, 199, args.pairs).round()]

    stage_rows, cpu_rows, acc_rows, dims_rows, t3_rows, pts_rows = [], [], [], [], [], []
    walls, cpus, trac_abs, trac_rel, near_abs, near_rel, near_own = [], [], [], [], [], [], []
    surf_p95, base_trac, rate_rows, dim_err, pts_off = [], [], [], [], []
    st_wall_all: dict[str, list] = {k: [] for k in STAGES}
    st_cpu_all: dict[str, list] = {k: [] for k in STAGES}
    for f in frames:
        i = f.index
        res = rec.reconstruct(f.image, f.right)
        # best of --repeat, separately for the wall and the CPU time of each stage and of the pair
        sw = {k: np.inf for k in STAGES}
        sc = {k: np.inf for k in STAGES}
        wall = cpu = np.inf
        for _ in range(args.repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            res = rec.reconstruct(f.image, f.right)
            wall = min(wall, time.perf_counter() - t0)
            cpu = min(cpu, time.process_time() - c0)
            for k in STAGES:
                sw[k] = min(sw[k], res.stage_seconds.get(k, 0.0))
                sc[k] = min(sc[k], res.stage_cpu_seconds.get(k, 0.0))
        walls.append(wall)
        cpus.append(cpu)
        for k in STAGES:
            st_wall_all[k].append(sw[k])
            st_cpu_all[k].append(sc[k])
        rate_rows.append((res.inlier_rate, res.inliers / max(res.keypoints["left"].get("described", 1), 1)))
        stage_rows.append((i, *(round(1e3 * sw[k], 1) for k in STAGES), round(1e3 * wall, 1)))
        cpu_rows.append((i, *(round(1e3 * sc[k], 1) for k in STAGES), round(1e3 * cpu, 1)))
        tr = f.meta["truth"]
        T = np.asarray(tr["tracers_mm"], float).reshape(-1, 3)
        zs = res.surface.at(T[:, 0], T[:, 1])
        e = np.abs(zs - T[:, 2])
        # the paper's protocol: heights of the 3 nearest matched points (those the surface keeps,
        # robust weight > 0.05) vs the tracer height
        keep = res.surface.weight > 0.05
        pts = res.xyz_mm[keep]
        d = np.linalg.norm(pts[None, :, :2] - T[:, None, :2], axis=2)
        nn = np.argsort(d, axis=1)[:, :3]
        en = np.abs(pts[nn, 2] - T[:, 2:3]).max(axis=1)
        own = np.abs(pts[nn, 2] - scene.height(pts[nn, 0], pts[nn, 1], i)).max(axis=1)   # their own error
        trac_abs += list(e)
        trac_rel += list(100 * e / np.abs(T[:, 2]))
        near_abs += list(en)
        near_rel += list(100 * en / np.abs(T[:, 2]))
        near_own += list(own)
        S = res.surface
        # the cloud (xyz.csv) against the true surface at each point's own x, y
        ep = np.abs(res.xyz_mm[:, 2] - scene.height(res.xyz_mm[:, 0], res.xyz_mm[:, 1], i))
        pts_off.append((float(np.mean(ep > 0.05)), float(ep.max())))
        pts_rows.append((i, res.points, f"{100 * np.mean(ep > 0.05):.1f}", f"{100 * np.mean(ep > 0.1):.1f}",
                         f"{np.median(ep):.4f}", f"{np.percentile(ep, 99):.4f}", f"{ep.max():.4f}"))
        dim_err.append((100 * (res.width_mm / tr["width_mm"] - 1), 100 * (res.length_mm / tr["length_mm"] - 1),
                        res.depth_mm - tr["depth_mm"], S.centre_mm[0] - tr["centre_mm"][0],
                        S.centre_mm[1] - tr["centre_mm"][1]))
        X, Y = np.meshgrid(S.x_mm, S.y_mm)
        E = np.abs(S.z_mm - scene.height(X, Y, i))
        p95m = float(np.nanpercentile(E[S.measured], 95))
        surf_p95.append(p95m)
        try:
            rb = base.reconstruct(f.image, f.right)
            eb = np.abs(rb.surface.at(T[:, 0], T[:, 1]) - T[:, 2])
            base_trac += list(eb)
        except Exception as exc:  # the sparse baseline may find no surface near a tracer
            base_trac += [np.nan] * len(T)
            print(f"  baseline without guided stage failed on pair {i}: {exc}")
        acc_rows.append((i, " ".join(f"{z:+.3f}" for z in T[:, 2]), " ".join(f"{v:.3f}" for v in e),
                         " ".join(f"{v:.3f}" for v in en), round(float(np.nanmax(100 * e / np.abs(T[:, 2]))), 2),
                         res.points, round(p95m, 4), round(float(np.nanpercentile(E[S.completed], 95)), 4)
                         if S.completed.any() else "-"))
        dims_rows.append((i, f"{res.depth_mm:.3f}/{tr['depth_mm']:.3f}", f"{res.width_mm:.2f}/{tr['width_mm']:.2f}",
                          f"{res.length_mm:.2f}/{tr['length_mm']:.2f}",
                          f"{S.centre_mm[0]:+.2f},{S.centre_mm[1]:+.2f} / {tr['centre_mm'][0]:+.2f},{tr['centre_mm'][1]:+.2f}"))
        # ---- Table 3 on this pair's putative matches: ratio 0.6 (the pipeline's) and 0.95 (a
        # paper-like set full of mismatches, to load the estimators)
        for ratio in (0.6, 0.95):
            pm = rec.putative_matches(f.image, f.right, ratio)
            uv_l, uv_r, uv_rw = pm["uv_left"], pm["uv_right"], pm["uv_right_warped"]
            truth = _correct_matches(scene.rig, scene, i, uv_l, uv_r)
            row = [i, ratio, pm["features_left"], len(uv_l), f"{int(truth.sum())} ({100 * truth.mean():.0f}%)"]
            for model, thr in (("homography", 3.0), ("fundamental", 1.0)):
                runs = {
                    "trad": lambda: pretested_ransac(uv_l, uv_r, model, thr, pretest=False, max_iterations=20000),
                    "improved": lambda: improved_ransac(uv_l, uv_r, uv_l, uv_rw, model=model, threshold_px=thr,
                                                        dd_px=rec.dd_px, min_len_px=3.0),
                    **({"improved t_p=3": lambda: improved_ransac(uv_l, uv_r, uv_l, uv_rw, model=model,
                                                                  threshold_px=thr, dd_px=rec.dd_px, min_len_px=3.0,
                                                                  t_p_px=thr)} if model == "homography" else {}),
                    "MAGSAC": lambda: opencv_ransac(uv_l, uv_r, "USAC_MAGSAC", model, thr),
                    "USAC": lambda: opencv_ransac(uv_l, uv_r, "USAC_DEFAULT", model, thr),
                }
                for name, fn in runs.items():
                    r = fn()
                    t = best_time(fn, 3)
                    row += [f"{r.n_inliers}/{100 * r.n_inliers / max(len(uv_l), 1):.1f}%/{_prec(r.inliers, truth)}/"
                            f"{_rec(r.inliers, truth)}", f"{1e3 * t:.1f}"]
            t3_rows.append(tuple(row))
    base.close()
    rec.close()

    print("== stage times, WALL (ms, best of the runs; the two images' stages run in parallel: the longer side) ==")
    print(table(stage_rows + [("median", *(round(1e3 * float(np.median(st_wall_all[k])), 1) for k in STAGES),
                                round(1e3 * float(np.median(walls)), 1))], ("pair", *STAGE_HEAD, "PAIR")))
    print("\n== stage times, CPU (ms, best of the runs; process time of all threads; the per-image stages: both "
          "worker threads) ==")
    print(table(cpu_rows + [("median", *(round(1e3 * float(np.median(st_cpu_all[k])), 1) for k in STAGES),
                              round(1e3 * float(np.median(cpus)), 1))], ("pair", *STAGE_HEAD, "PAIR")))
    wall_b, wall_m, cpu_m = min(walls), float(np.median(walls)), float(np.median(cpus))
    print(f"\ninlier rate: RANSAC inliers / matches {100 * np.min([r[0] for r in rate_rows]):.1f}-"
          f"{100 * np.max([r[0] for r in rate_rows]):.1f} %; inliers / features of the left image (the paper's "
          f"Table 3 denominator) {100 * np.min([r[1] for r in rate_rows]):.1f}-{100 * np.max([r[1] for r in rate_rows]):.1f} %"
          f"   (paper {PAPER_RATE[0]}-{PAPER_RATE[1]} %)")
    cpu_max, wall_max = max(cpus), max(walls)
    print(f"whole pair, WALL: best {1e3 * wall_b:.0f} ms, median {1e3 * wall_m:.0f} ms, worst {1e3 * wall_max:.0f} ms; "
          f"CPU (all threads): best {1e3 * min(cpus):.0f} ms, median {1e3 * cpu_m:.0f} ms, worst {1e3 * cpu_max:.0f} ms"
          f"   (bar <= {1e3 * BAR_PAIR_S:.0f} ms)")
    print(f"  vs the paper's improved RANSAC alone ({PAPER_RANSAC_S[0]}-{PAPER_RANSAC_S[1]} s), median pair: "
          f"from WALL {PAPER_RANSAC_S[0] / wall_m:.0f}x-{PAPER_RANSAC_S[1] / wall_m:.0f}x, from CPU "
          f"{PAPER_RANSAC_S[0] / cpu_m:.0f}x-{PAPER_RANSAC_S[1] / cpu_m:.0f}x faster for the WHOLE pair (bar >= {BAR_RATIO:.0f}x)")
    ok_cpu = cpu_max <= BAR_PAIR_S and PAPER_RANSAC_S[0] / cpu_max >= BAR_RATIO
    ok_wall = wall_m <= BAR_PAIR_S and PAPER_RANSAC_S[0] / wall_m >= BAR_RATIO
    print(f"  bar verdict (uses CPU time: the bar is for wall time on an idle machine, which the CPU time of all threads "
          f"bounds from above; this machine's load inflates the wall time): every pair's CPU <= {1e3 * BAR_PAIR_S:.0f} ms "
          f"and >= {BAR_RATIO:.0f}x: {'MET' if ok_cpu else 'NOT MET'} (worst {1e3 * cpu_max:.0f} ms, "
          f"{PAPER_RANSAC_S[0] / cpu_max:.0f}x); by the loaded wall time (median) it would be "
          f"{'met' if ok_wall else 'not met'}")

    print("\n== tracer particles (section 7.2) ==")
    print(table(acc_rows, ("pair", "tracer z (mm)", "|err| surface", "|err| 3 nearest (Table 4)",
                           "max rel %", "points", "surf p95 (measured)", "p95 (completed)")))
    ta, tr_ = np.asarray(trac_abs), np.asarray(trac_rel)
    na, nr = np.asarray(near_abs), np.asarray(near_rel)
    print(f"\nsurface at the tracers: max |err| {np.nanmax(ta):.4f} mm, max relative {np.nanmax(tr_):.2f} % over "
          f"{np.isfinite(ta).sum()} tracers ({np.isnan(ta).sum()} without surface)   bar <= 0.05 mm and <= 4 %; "
          f"paper {PAPER_TRACER[0]} mm / {PAPER_TRACER[1]} %")
    print(f"paper protocol (3 nearest matched points): max |err| {np.nanmax(na):.4f} mm, max relative "
          f"{np.nanmax(nr):.2f} %   (includes the true height change between tracer and neighbour; those "
          f"points' own error against the truth at their own x, y: max {np.nanmax(near_own):.4f} mm)")
    bt = np.asarray(base_trac)
    if np.isfinite(bt).any():
        print(f"baseline without the guided stage: max |err| {np.nanmax(bt):.4f} mm "
              f"({np.isnan(bt).sum()} tracers without surface)")
    print(f"whole surface vs truth: median of per-pair p95 |err| {np.median(surf_p95):.4f} mm")

    print("\n== pool measures (reconstructed / truth) ==")
    print(table(dims_rows, ("pair", "depth mm", "width mm", "length mm", "centre x,y / truth")))
    de = np.asarray(dim_err)
    print(f"error ranges over {len(de)} pairs: width {de[:, 0].min():+.1f} .. {de[:, 0].max():+.1f} %, length "
          f"{de[:, 1].min():+.1f} .. {de[:, 1].max():+.1f} %, depth {de[:, 2].min():+.3f} .. {de[:, 2].max():+.3f} mm, "
          f"centre x {de[:, 3].min():+.2f} .. {de[:, 3].max():+.2f} mm, centre y {de[:, 4].min():+.2f} .. "
          f"{de[:, 4].max():+.2f} mm")

    print("\n== the point cloud (xyz.csv) against the true surface at each point's x, y ==")
    print(table(pts_rows, ("pair", "points", "% > 0.05 mm", "% > 0.1 mm", "median |err|", "p99", "max")))
    po = np.asarray(pts_off)
    print(f"points off by more than 0.05 mm: {100 * po[:, 0].min():.1f}-{100 * po[:, 0].max():.1f} % per pair, worst "
          f"{po[:, 1].max():.3f} mm (the surface's robust LOWESS down-weights them; the bar applies to the surface)")

    print("\n== Table 3 repeated: inliers / rate / precision / recall, and time (ms), of each estimator ==")
    print("   H = the paper's homography model (Eq. 24-26, 3 px), F = fundamental matrix (1 px); trad = plain RANSAC")
    print("   (every sample verified, up to 20000), improved = pre-processing (Eq. 20-23) + pre-test (Eq. 24-26);")
    print("   precision / recall against the true matches on the surface (from the simulator)")
    hdr = ["pair", "ratio", "features", "matches", "true"]
    for model in ("H", "F"):
        for name in (("trad", "improved", "improved t_p=3", "MAGSAC", "USAC") if model == "H"
                     else ("trad", "improved", "MAGSAC", "USAC")):
            hdr += [f"{model}:{name}", "ms"]
    print(table(t3_rows, tuple(hdr)))
    print(f"paper: traditional RANSAC {PAPER_TRAD_S[0]}-{PAPER_TRAD_S[1]} s, improved {PAPER_RANSAC_S[0]}-"
          f"{PAPER_RANSAC_S[1]} s, improved inlier rate {PAPER_RATE[0]}-{PAPER_RATE[1]} % of its feature points")
    print("note: with this rig a point 1 mm off a plane moves ~26 px, so no homography holds the curved pool: the")
    print("      paper's model keeps only a band of the surface (recall ~45-65 %), and with its t_p = 0.6 px the")
    print("      pre-test rejects nearly every homography sample; the fundamental matrix keeps the whole pool.")
    return 0


def _rec(mask: np.ndarray, truth: np.ndarray) -> str:
    n = int(truth.sum())
    return f"{100 * (mask & truth).sum() / n:.0f}%" if n else "-"


def _prec(mask: np.ndarray, truth: np.ndarray) -> str:
    n = int(mask.sum())
    return f"{100 * (mask & truth).sum() / n:.0f}%" if n else "-"


def _to_warped(H: np.ndarray, uv_r: np.ndarray) -> np.ndarray:
    import cv2

    if len(uv_r) == 0:
        return uv_r
    return cv2.perspectiveTransform(np.asarray(uv_r, np.float64).reshape(-1, 1, 2), np.linalg.inv(H)).reshape(-1, 2)
