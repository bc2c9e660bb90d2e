"""The default simulated cell: a profile sensor scanning a weld bead on a plate.

Scene "cell" (the embedded default, the demo and a test bed): the torch-mounted profile sensor
(core.sim.profile_sensor) travels along +y over a bead on a plate at ``speed_mm_s`` (6 mm/s) and
``fps`` (50 frames/s), i.e. a profile every 0.12 mm, fine enough for the 0.8 mm roughness cut-off
(the grading thresholds were calibrated on a 0.05 mm grid, so live cell passes are analysed but
not graded; ``make_cell(speed_mm_s=2.5)`` gives a graded pass);
every frame is the camera image of the laser line (1280x1024, 8 bit, shot + read noise) with
ground truth. Frame timestamps are scene time: a realtime source delivers frames as fast as they
render up to that rate, so the demo may run slower than real time but its data stay consistent.
Frame i is a function of (seed, i) only: its sensor noise comes from ``default_rng((seed, i))``.
The simulator's helper thread (``core.sim.laser.worker_pool``) casts half of the coarse rays and
then draws that noise (``core.sim.sensor.draw_normals``) while this thread renders the laser band,
which uses the second core without changing a value.

Frame.meta: ``encoder_mm`` (travel), ``T_work_sensor`` (4x4, mm), ``truth``:
``stripe_v_px`` (per column, NaN where the line is not visible) and ``profile_work_mm``
(every 8th column's true 3-D point in the workpiece frame, to keep metadata small).
"""
from __future__ import annotations

from concurrent.futures import Future

import numpy as np

from core.camera import make_T
from core.frame import Frame
from core.sim.laser import _render_laser_view, on_helper_thread, worker_pool
from core.sim.profile_sensor import ProfileSensorRig
from core.sim.scenes import register_scene
from core.sim.sensor import draw_normals, expose_with_normals
from core.sim.workpiece import HeightGrid, bead_on_plate


class LaserScanScene:
    """A profile sensor moving along a workpiece. Finite: ``n_frames`` covers the travel."""

    def __init__(self, work: HeightGrid, rig: ProfileSensorRig | None = None, name: str = "cell",
                 speed_mm_s: float = 6.0, fps: float = 50.0, travel_mm: float = 200.0, start_mm: float = 0.0,
                 read_noise_dn: float = 2.0, gain: float = 1.0, seed: int = 0, laser_on: bool = True) -> None:
        self.work = work
        self.rig = rig or ProfileSensorRig()
        self.camera = self.rig.camera
        self.name = name
        self.nominal_fps = fps
        self.speed_mm_s = speed_mm_s
        self.start_mm = start_mm
        self.n_frames = max(1, int(travel_mm / speed_mm_s * fps))
        self.read_noise_dn = read_noise_dn
        self.gain = gain
        self.seed = seed
        self.laser_on = laser_on

    def T_work_sensor(self, index: int) -> np.ndarray:
        y = self.start_mm + index * self.speed_mm_s / self.nominal_fps
        return make_T(np.eye(3), [0.0, y, 0.0])

    def render(self, index: int) -> Frame:
        T_ws = self.T_work_sensor(index)
        T_cam_work = self.rig.T_cam_sensor @ np.linalg.inv(T_ws)
        laser = self.rig.laser_in(T_ws) if self.laser_on else None
        # The noise of frame `index` comes from default_rng((seed, index)); the helper thread draws
        # it while this thread renders the laser band (after both have cast the coarse rays).
        noise: list[Future] = []
        shape = (self.camera.height, self.camera.width)

        def draw_noise() -> None:
            rng = np.random.default_rng((self.seed, index))
            if on_helper_thread():  # rendered on the helper thread itself: draw inline
                done: Future = Future()
                done.set_result(draw_normals(rng, shape))
                noise.append(done)
            else:
                noise.append(worker_pool().submit(draw_normals, rng, shape))

        try:
            out = _render_laser_view(self.camera, T_cam_work, self.work, laser, seed=self.seed, after_coarse=draw_noise)
        finally:
            normals = noise[0].result() if noise else None  # (also when the render raised: no stray work)
        img = expose_with_normals(out.radiance, normals, read_noise_dn=self.read_noise_dn, gain=self.gain,
                                  blur_sigma_px=0.6)
        truth = {
            "stripe_v_px": out.stripe_v_px.tolist(),
            "profile_work_mm": out.stripe_points_mm[::8].tolist(),
        }
        meta = {"scene": self.name, "encoder_mm": float(T_ws[1, 3]), "T_work_sensor": T_ws.tolist(), "truth": truth}
        return Frame(index, index / self.nominal_fps, img, meta=meta)


@register_scene("cell", "Profile sensor scanning a weld bead on a plate (default)")
def make_cell(seed: int = 0, **options) -> LaserScanScene:
    work = bead_on_plate(seed=seed, length_mm=260.0)
    return LaserScanScene(work, seed=seed, **options)
