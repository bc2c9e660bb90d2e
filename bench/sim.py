"""bench sim: render time per frame of the simulated cell (target < 100 ms at 1280x1024).

Baseline measured in the same run: the same frame rendered without the cached ray map and
band-limited refinement (every ray iterated to full precision, ray map rebuilt).
"""
from __future__ import annotations

import argparse

import numpy as np

from bench._util import best_time, table


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench sim")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)

    from core.sim import render as R
    from core.sim.laser import render_laser_view
    from core.sim.scenes import make_scene
    from core.sim.sensor import expose

    scene = make_scene("cell")
    scene.render(0)  # builds the ray map cache
    t_frame = best_time(lambda: scene.render(7), args.repeat)

    T_ws = scene.T_work_sensor(7)
    T_cam_work = scene.rig.T_cam_sensor @ np.linalg.inv(T_ws)
    laser = scene.rig.laser_in(T_ws)

    def baseline():
        scene.camera.__dict__.pop("_ray_cache", None)
        scene.camera.__dict__.pop("_world_dir_cache", None)
        pts, valid = R.intersect_heightfield(scene.camera, T_cam_work, scene.work.height, 1, z_guess=2.7, iterations=10)
        return pts, valid

    t_base = best_time(baseline, max(1, args.repeat // 2))
    scene.render(0)
    out = render_laser_view(scene.camera, T_cam_work, scene.work, laser)
    t_expose = best_time(lambda: expose(out.radiance, np.random.default_rng(0), read_noise_dn=2.0), args.repeat)

    w, h = scene.camera.size
    rows = [
        ("cell frame (render + sensor)", f"{w}x{h}", t_frame * 1e3, "< 100 ms (issue 2)", f"{t_base / t_frame:.2f}x vs baseline"),
        ("baseline: uncached full-precision intersection only", f"{w}x{h}", t_base * 1e3, "-", "1.00x"),
        ("sensor model (noise, quantise)", f"{w}x{h}", t_expose * 1e3, "-", "-"),
    ]
    print(table(rows, ("stage", "size", "best ms", "target", "speed-up")))
    print(f"frame rate of the live demo: {1 / t_frame:.1f} fps (best of {args.repeat}; timings on a shared 2-core machine)")
    return 0
