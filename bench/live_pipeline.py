"""Benchmark of the live laser pipeline (core.laser.live + app.live.laser_processor) on the cell.

    python -m bench live-pipeline [--frames 6] [--repeat 5]

Per 1280x1024 frame, best of ``--repeat`` (the machine may be loaded): the stripe detector alone
(the baseline: the issue-4 bar is <= 5 ms), ``LiveProfiler.process`` (stripe + profile +
per-column flags, lost-column x and intensity + scan placement) and the GUI pipeline's
``process`` (the same plus writing ``Frame.meta``), the overhead ratio against the stripe, the
metadata's JSON size (what a recording stores per frame besides the PNG), and the accuracy of
the measured points against the simulator's truth (median |dz| in the workpiece frame).
"""
from __future__ import annotations

import argparse
import copy
import json

import numpy as np

from bench._util import best_time, table


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench live-pipeline")
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)

    from app.context import AppContext
    from app.live.laser_processor import LaserPipeline
    from core.io.atomic import _json_default
    from core.laser.live import LiveProfiler, nominal_calibration_for
    from core.laser.stripe import extract_stripe
    from core.sim.cell import make_cell

    sc = make_cell()
    frames = [sc.render(i) for i in range(0, 25 * args.frames, 25)]
    prof = LiveProfiler(nominal_calibration_for("cell"))
    pipe = LaserPipeline(AppContext())
    rows = []
    t_stripe, t_live, t_pipe, sizes, dz = [], [], [], [], []
    for f in frames:
        enc = f.meta["encoder_mm"]
        ts = best_time(lambda: extract_stripe(f.image), args.repeat)
        tl = best_time(lambda: prof.process(f.image, encoder_mm=enc), args.repeat)

        def run_pipe():
            g = copy.copy(f)
            g.meta = dict(f.meta)
            pipe.process(g)
            return g

        tp = best_time(run_pipe, args.repeat)
        g = run_pipe()
        added = {k: g.meta[k] for k in ("scan_points_mm", "profile", "laser", "figures")}
        size = len(json.dumps(added, default=_json_default))
        pts = np.asarray(g.meta["scan_points_mm"])
        tw = np.asarray(f.meta["truth"]["profile_work_mm"])
        o = np.argsort(pts[:, 0])
        d = np.nanmedian(np.abs(np.interp(tw[:, 0], pts[o, 0], pts[o, 2], left=np.nan, right=np.nan) - tw[:, 2]))
        t_stripe.append(ts), t_live.append(tl), t_pipe.append(tp), sizes.append(size), dz.append(d)
        rows.append((f.index, 1e3 * ts, 1e3 * tl, 1e3 * tp, tp / ts, size / 1024, 1e3 * d))
    print(table(rows, ("frame", "stripe ms", "profiler ms", "pipeline ms", "pipeline/stripe", "meta kB", "|dz| um")))
    print()
    print(f"median per frame: stripe {1e3 * np.median(t_stripe):.2f} ms (bar <= 5 ms), profiler {1e3 * np.median(t_live):.2f} ms, "
          f"GUI pipeline {1e3 * np.median(t_pipe):.2f} ms = {np.median(t_pipe) / np.median(t_stripe):.2f} x the stripe alone; "
          f"metadata {np.median(sizes) / 1024:.0f} kB JSON per frame; median |dz| vs truth {1e3 * np.median(dz):.1f} um")
    print("(best of %d per frame; timings on a shared machine may be loaded)" % args.repeat)
    return 0
