"""bench seam: the simulated replica of paper 003's experiment, accuracy and per-frame speed.

    .venv/bin/python -m bench seam [--frames N] [--seed S] [--step K]

Torch path crossing the seam from +1.5 mm to -1.5 mm over 250 mm, 0.2 mm gap, 500 A arc, at
15 frames/s and 5 mm/s (750 frames), **every frame processed** (the paper took every third).
Accuracy after the first 20 mm against the simulator's truth (the seam's lateral offset from
the torch axis where it meets the pool), next to the paper's figure (mean 0.0303 mm) and to a
"paper-literal" baseline run on the same frames: the seam at the curvature maximum (no sub-pixel
refinement), the parabola fitted to the whole arc perimeter, no temporal filter.

Speed at the paper's image size (1280 x 1024): best-of-N and the run's p50 / p99 of the
per-frame pipeline (adaptive ROI2 and whole-band search), against a straightforward baseline:
the whole frame denoised and every window's descriptors computed one by one (as in training).
Timings: wall clock and, beside it, the CPU time of the calling thread (``time.thread_time``),
which other jobs on a shared machine do not inflate: read best-of-N wall and the CPU figures as
the speed, the wall percentiles as what load does to it.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from bench._util import table
from core.seam.arc import arc_centreline
from core.seam.denoise import denoise
from core.seam.deviation import FilterParams
from core.seam.model_file import load_model
from core.seam.noise_type import identify_noise
from core.seam.pipeline import SeamConfig, SeamPipeline
from core.seam.seam_point import seam_point
from core.seam.seam_roi import STRIDE, WIN_H, WIN_W, band_rect, fuse_windows, window_hog, window_lbp
from core.sim.ktig import KtigScene

PAPER_MEAN_MM = 0.0303


def _stats(err: np.ndarray) -> tuple[float, float]:
    e = np.abs(err)
    return (float(e.mean()), float(e.max())) if e.size else (float("nan"), float("nan"))


def naive_frame(pipe: SeamPipeline, gray: np.ndarray) -> None:
    """Baseline implementation of one frame: whole-frame denoise, per-window descriptors."""
    model = pipe.model
    kind = identify_noise(gray).kind
    work = denoise(gray, kind)
    arc_centreline(work, pipe.arc_roi)
    band = band_rect(pipe.search_roi, gray.shape)
    ny, nx = (band[3] - WIN_H) // STRIDE + 1, (band[2] - WIN_W) // STRIDE + 1
    hs = np.empty((ny, nx), np.float32)
    ls = np.empty((ny, nx), np.float32)
    for j in range(ny):
        for i in range(nx):
            x, y = band[0] + STRIDE * i, band[1] + STRIDE * j
            hs[j, i] = window_hog(work, x, y) @ model.hog_w + model.hog_b
            ls[j, i] = window_lbp(work, x, y) @ model.lbp_w + model.lbp_b
    r = fuse_windows(band, hs, ls)
    if r.ok:
        seam_point(work, r.roi)


def _best_wall_cpu(fn, repeat: int) -> tuple[float, float]:
    """(best wall s, best CPU s of this thread) over ``repeat`` calls."""
    bw = bc = float("inf")
    for _ in range(repeat):
        t, c = time.perf_counter(), time.thread_time()
        fn()
        bw, bc = min(bw, time.perf_counter() - t), min(bc, time.thread_time() - c)
    return bw, bc


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench seam", description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--step", type=int, default=1, help="process every K-th frame (1 = every frame)")
    ap.add_argument("--frames", type=int, default=None, help="limit the number of frames")
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args(argv)

    scene = KtigScene(seed=a.seed, gap_mm=0.2, current_a=500.0, dev_start_mm=1.5, dev_end_mm=-1.5, travel_mm=250.0)
    model = load_model()
    ours = SeamPipeline(model, SeamConfig(mm_per_px=0.023))
    literal = SeamPipeline(model, SeamConfig(mm_per_px=0.023, refine_seam=False, arc_edge="perimeter",
                                             filter=FilterParams(mode="none", confirm_frames=1, gate_mm=1e9)))
    idx = list(range(0, scene.n_frames, a.step))[: a.frames]
    rows = {"ours": [], "literal": []}
    held = {"ours": 0, "literal": 0}
    times: list[float] = []
    cpus: list[float] = []
    torch_err = []
    n_after = 0
    t0 = time.time()
    keep = None
    for i in idx:
        f = scene.render(i)
        tr = f.meta["truth"]
        s = f.meta["encoder_mm"]
        for name, pipe in (("ours", ours), ("literal", literal)):
            r = pipe.process(f)
            if name == "ours" and i > 0:
                times.append(r.elapsed_ms)
                if r.cpu_ms is not None:
                    cpus.append(r.cpu_ms)
            if s < 20.0:
                continue
            if r.valid:
                rows[name].append(tr["deviation_mm"] - r.deviation_mm)
                if name == "ours":
                    torch_err.append(tr["deviation_at_torch_mm"] - r.deviation_mm)
            else:
                held[name] += 1
        if s >= 20.0:
            n_after += 1
        if i == idx[len(idx) // 2]:
            keep = f
    wall = time.time() - t0
    m_o, x_o = _stats(np.array(rows["ours"]))
    m_l, x_l = _stats(np.array(rows["literal"]))
    m_t, x_t = _stats(np.array(torch_err))
    print(f"Replica of paper 003, section 6: {len(idx)} frames ({'every frame' if a.step == 1 else f'every {a.step}th'}), "
          f"{n_after} after the first 20 mm; {wall:.0f} s including rendering.")
    print(table([
        ("paper 003 (every 3rd frame, real welds)", PAPER_MEAN_MM, "~0.1", "-", "1.00"),
        ("Weldscope", m_o, x_o, f"{held['ours']}/{n_after}", f"{m_o / PAPER_MEAN_MM:.3f}"),
        ("paper-literal baseline (same frames)", m_l, x_l, f"{held['literal']}/{n_after}", f"{m_l / PAPER_MEAN_MM:.3f}"),
        ("Weldscope vs deviation at the torch axis", m_t, x_t, "-", f"{m_t / PAPER_MEAN_MM:.3f}"),
    ], ("after 20 mm", "mean |error| mm", "max |error| mm", "held", "mean / paper")))
    print(f"bars: mean <= 0.03 mm -> {'PASS' if m_o <= 0.03 else 'FAIL'};  max <= 0.1 mm -> {'PASS' if x_o <= 0.1 else 'FAIL'}"
          f";  Weldscope / literal baseline mean error = {m_o / m_l:.2f}")
    print("(the last row compares with the offset at the torch itself: the seam point is "
          f"{scene.render(idx[-1]).meta['truth']['lookahead_mm']:.1f} mm ahead of it, and the seam runs at "
          f"{abs(scene.dev_end_mm - scene.dev_start_mm) / scene.travel_mm * 1000:.0f} um/mm to the path)")

    # --- speed at 1280 x 1024
    t = np.array(times)
    pipe = SeamPipeline(model, SeamConfig(mm_per_px=0.023))
    pipe.process(keep)
    f2 = scene.render(idx[len(idx) // 2] + 1)

    def tracked():
        pipe.process(f2)

    def full_band():
        pipe._last_roi2 = None
        pipe.process(f2)

    bt_track, ct_track = _best_wall_cpu(tracked, a.repeat)
    bt_full, ct_full = _best_wall_cpu(full_band, a.repeat)
    bt_naive, ct_naive = _best_wall_cpu(lambda: naive_frame(pipe, f2.image), max(2, a.repeat // 3))
    h, w = keep.image.shape[:2]
    c = np.array(cpus) if cpus else np.array([np.nan])
    print(f"\nPer-frame pipeline at {w} x {h} px (bar <= 10 ms; machine shared with other jobs, load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores):")
    print(table([
        ("adaptive ROI2 (tracking), best of %d" % a.repeat, bt_track * 1e3, ct_track * 1e3,
         f"{bt_naive / bt_track:.0f}x"),
        ("whole search band, best of %d" % a.repeat, bt_full * 1e3, ct_full * 1e3, f"{bt_naive / bt_full:.0f}x"),
        ("replica run p50", float(np.percentile(t, 50)), float(np.percentile(c, 50)), ""),
        ("replica run p99", float(np.percentile(t, 99)), float(np.percentile(c, 99)), ""),
        ("baseline: whole-frame denoise, per-window descriptors", bt_naive * 1e3, ct_naive * 1e3, "1x"),
    ], ("", "wall ms", "CPU ms", "speed-up vs baseline (wall)")))
    ok = m_o <= 0.03 and x_o <= 0.1 and bt_track * 1e3 <= 10.0
    print(f"per-frame bar (best-of): {'PASS' if bt_track * 1e3 <= 10 else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    import sys

    sys.exit(main(sys.argv[1:]))
