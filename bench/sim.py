"""bench sim: render time per frame of the simulated cell (target < 100 ms at 1280x1024).

Two baselines measured in the same run:
- "reference frame": the same frame through the straightforward code path kept next to the fast
  one (``core.sim.laser._render_laser_view_reference`` with ``render._secant_heightfield_reference``,
  then ``core.sim.sensor._expose_reference``); the bench first checks that both paths give the same
  image and ground truth, value for value, so the speed-up costs no accuracy;
- "full-precision intersection": every ray iterated to 1e-4 mm without the cached ray map or the
  band-limited refinement (the intersection alone, no shading or sensor), as first written.

Both baselines run the code as it was before the fast path, height-grid lookups included (the
bench swaps ``HeightGrid._lookup``/``normals`` back to the old versions while it times them), so
the ratios are against the old code, not against old algorithms on new plumbing.

Timings are best-of-N (and the frame medians), interleaved (fast, reference, fast, ...) so that the load of a shared
machine hits both alike.
"""
from __future__ import annotations

import argparse
import contextlib
import time

import numpy as np

from bench._util import best_time, table


def _lookup_before(self, grid: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``HeightGrid._lookup`` as it was before the fast path (one-row remap chunks, extra copies)."""
    import cv2

    mx = ((np.asarray(x, np.float32) - np.float32(self.x0)) / np.float32(self.dx)).astype(np.float32)
    my = ((np.asarray(y, np.float32) - np.float32(self.y0)) / np.float32(self.dx)).astype(np.float32)
    shape = mx.shape
    mx2 = mx.reshape(shape[0], -1) if mx.ndim >= 2 else mx.reshape(1, -1)
    my2 = my.reshape(mx2.shape)
    out = np.empty(mx2.shape, np.float32)
    step = 32000
    for c in range(0, mx2.shape[1], step):
        out[:, c:c + step] = cv2.remap(grid, mx2[:, c:c + step], my2[:, c:c + step], cv2.INTER_LINEAR,
                                       borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(shape)


def _normals_before(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``HeightGrid.normals`` as it was before (np.linalg.norm)."""
    gx, gy = self.gradient(x, y)
    n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


@contextlib.contextmanager
def _heightgrid_before():
    """Run the reference path with the height-grid lookups as they were (values are the same)."""
    from core.sim.workpiece import HeightGrid

    saved = HeightGrid._lookup, HeightGrid.normals
    HeightGrid._lookup, HeightGrid.normals = _lookup_before, _normals_before
    try:
        yield
    finally:
        HeightGrid._lookup, HeightGrid.normals = saved


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench sim")
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)

    from core.sim import render as R
    from core.sim.laser import _render_laser_view_reference, render_laser_view
    from core.sim.scenes import make_scene
    from core.sim.sensor import _expose_reference, expose

    scene = make_scene("cell")
    scene.render(0)  # builds the per-camera caches
    index = 7
    T_ws = scene.T_work_sensor(index)
    T_cam_work = scene.rig.T_cam_sensor @ np.linalg.inv(T_ws)
    laser = scene.rig.laser_in(T_ws)
    opts = dict(read_noise_dn=scene.read_noise_dn, gain=scene.gain, blur_sigma_px=0.6)

    def reference_frame() -> tuple:
        with _heightgrid_before():
            out = _render_laser_view_reference(scene.camera, T_cam_work, scene.work, laser, seed=scene.seed)
        img = _expose_reference(out.radiance, np.random.default_rng((scene.seed, index)), **opts)
        return out, img

    def reference_render() -> object:
        with _heightgrid_before():
            return _render_laser_view_reference(scene.camera, T_cam_work, scene.work, laser)

    # the fast frame must equal the reference frame (same generator seed), truth included
    frame = scene.render(index)
    ref_out, ref_img = reference_frame()
    same_image = bool(np.array_equal(frame.image, ref_img))
    same_truth = bool(np.array_equal(np.asarray(frame.meta["truth"]["stripe_v_px"]), ref_out.stripe_v_px,
                                     equal_nan=True))

    fast_t, ref_t, render_t, ref_render_t, exp_t, ref_exp_t = ([] for _ in range(6))
    out = render_laser_view(scene.camera, T_cam_work, scene.work, laser, seed=scene.seed)
    for _ in range(args.repeat):
        for fn, acc in ((lambda: scene.render(index), fast_t), (reference_frame, ref_t),
                        (lambda: render_laser_view(scene.camera, T_cam_work, scene.work, laser), render_t),
                        (reference_render, ref_render_t),
                        (lambda: expose(out.radiance, np.random.default_rng(0), **opts), exp_t),
                        (lambda: _expose_reference(out.radiance, np.random.default_rng(0), **opts), ref_exp_t)):
            t = time.perf_counter()
            fn()
            acc.append(time.perf_counter() - t)
    t_frame, t_ref = min(fast_t), min(ref_t)
    t_render, t_ref_render = min(render_t), min(ref_render_t)
    t_exp, t_ref_exp = min(exp_t), min(ref_exp_t)

    def baseline():
        scene.camera.__dict__.pop("_ray_cache", None)
        scene.camera.__dict__.pop("_world_dir_cache", None)
        o, dx, dy, dz, inv_dz = R.world_ray_components(scene.camera, T_cam_work, 1)
        with _heightgrid_before():
            t1, f1, bad = R._secant_heightfield_reference(o, dx, dy, dz, inv_dz, scene.work.height, 2.7, 10, 1e-4)
        return np.stack([o[0] + t1 * dx, o[1] + t1 * dy, o[2] + t1 * dz], axis=-1), (t1 > 0) & (np.abs(f1) < 1e-3) & ~bad

    t_base = best_time(baseline, max(1, args.repeat // 2))
    scene.render(0)

    w, h = scene.camera.size
    rows = [
        ("cell frame (render + sensor)", f"{w}x{h}", t_frame * 1e3, "< 100 ms (issue 2)",
         f"{t_ref / t_frame:.2f}x vs reference, {t_base / t_frame:.2f}x vs full-precision"),
        ("  reference frame (straightforward code path)", f"{w}x{h}", t_ref * 1e3, "-", "1.00x"),
        ("render_laser_view", f"{w}x{h}", t_render * 1e3, "-", f"{t_ref_render / t_render:.2f}x vs reference"),
        ("  reference render", f"{w}x{h}", t_ref_render * 1e3, "-", "1.00x"),
        ("sensor model (blur, noise, quantise)", f"{w}x{h}", t_exp * 1e3, "-", f"{t_ref_exp / t_exp:.2f}x vs reference"),
        ("  reference sensor model", f"{w}x{h}", t_ref_exp * 1e3, "-", "1.00x"),
        ("full-precision intersection only (uncached)", f"{w}x{h}", t_base * 1e3, "-", "-"),
    ]
    print(table(rows, ("stage", "size", "best ms", "target", "speed-up")))
    print(f"fast frame == reference frame: image {'identical' if same_image else 'DIFFERENT'}, "
          f"stripe truth {'identical' if same_truth else 'DIFFERENT'}")
    print(f"median of {args.repeat}: frame {np.median(fast_t) * 1e3:.1f} ms fast, {np.median(ref_t) * 1e3:.1f} ms "
          f"reference ({np.median(ref_t) / np.median(fast_t):.2f}x); the fast frame uses the simulator's helper "
          f"thread (half the coarse rays, the noise draws), so it gains most when the second core is free")
    print(f"frame rate of the live demo: {1 / t_frame:.1f} fps, real time needs {scene.nominal_fps:.0f} "
          f"(best of {args.repeat}; timings on a shared 2-core machine)")
    return 0 if same_image and same_truth else 1
