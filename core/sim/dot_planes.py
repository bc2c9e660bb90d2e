"""Scene "dot-planes": the dot-matrix target stepped through the stage planes, seen by the
paper-002 stereo rig (``core.sim.stereo_rig``), colour stereo pairs with ground truth.

Frame ``index`` shows plane ``(index // hold_frames) % n_planes`` at stage position
``y = first_mm + plane * step_mm`` (default -10.0 ... +10.0 mm, 0.5 mm steps, 41 planes).
``Frame.image`` is the left image, ``Frame.right`` the right one (BGR uint8, 600x500).
``Frame.meta``: ``stage_y_mm`` and ``encoder_mm`` (the stage position, as a controller would
report it), ``plane_index``, ``scene``, and ``truth``:

    {"y_mm": ..., "plane_index": ..., "T_world_target": 4x4, "pitch_mm": ...,
     "dots_left": [[a, b, u, v], ...], "dots_right": [...],   # projected dot centres, in view
     "origin_left": [u, v] | None, "origin_right": [u, v] | None,
     "origin_hidden": bool, "occluded": str | None}

Rendering: exact ray/plane intersection with area supersampling, Lambertian shading with an
uneven light (a side gradient and lens vignetting), depth-dependent defocus blur (thin lens,
F/5.6), shot and read noise, 8-bit quantisation. ``validation_points`` gives world points
inside the calibrated volume with their exact pixel pairs.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calibration_targets.dot_matrix import DotMatrixTarget, default_target
from core.camera import apply_T, make_T
from core.frame import Frame
from core.sim.render import downsample, intersect_plane
from core.sim.scenes import register_scene
from core.sim.sensor import expose
from core.sim.stereo_rig import NOMINAL_FPS, StereoRig, default_rig

#: Rotation target frame -> world: x_t = world x, y_t = world z, z_t = world -y.
R_WORLD_TARGET = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def T_world_target(y_mm: float) -> np.ndarray:
    """Pose of the target (frame: see ``calibration_targets.dot_matrix``) at stage position y (mm)."""
    return make_T(R_WORLD_TARGET, [0.0, float(y_mm), 0.0])


@dataclass
class DotPlanesScene:
    """The stepped dot target (see the module docstring).

    Attributes:
        rig, target: the stereo rig and the dot-matrix target.
        first_mm, step_mm, n_planes: the stage planes.
        seed: noise seed (each frame/camera gets its own stream, reproducibly).
        supersample: sub-pixel samples per axis.
        noise: shot/read noise on (False: noiseless images).
        hold_frames: consecutive frames showing the same plane (a live stream at a stage stop).
        origin_hidden_planes: planes where the red dot is covered (printed black): bad input.
        occluded_planes: {plane: "left-half" | "top-half"} planes where a grey card hides half
            of the grid (in the target frame: x_t > 0, or y_t > 0).
        illumination: radiance of white paper facing the camera at the image centre.
    """

    rig: StereoRig = field(default_factory=default_rig)
    target: DotMatrixTarget = field(default_factory=default_target)
    first_mm: float = -10.0
    step_mm: float = 0.5
    n_planes: int = 41
    seed: int = 0
    supersample: int = 2
    noise: bool = True
    hold_frames: int = 1
    origin_hidden_planes: tuple[int, ...] = ()
    occluded_planes: dict = field(default_factory=dict)
    illumination: float = 0.9
    name: str = "dot-planes"
    nominal_fps: float = NOMINAL_FPS

    @property
    def n_frames(self) -> int:
        """Frames in one pass over all planes."""
        return self.n_planes * max(int(self.hold_frames), 1)

    @property
    def planes_y_mm(self) -> np.ndarray:
        return self.first_mm + self.step_mm * np.arange(self.n_planes)

    def plane_of(self, index: int) -> int:
        return (int(index) // max(int(self.hold_frames), 1)) % self.n_planes

    # ------------------------------------------------------------------ rendering
    def _albedo(self, plane: int):
        t = self.target
        hidden = plane in self.origin_hidden_planes
        occl = self.occluded_planes.get(plane)

        def fn(x: np.ndarray, y: np.ndarray) -> np.ndarray:
            a = t.albedo_bgr(x, y)
            if hidden:  # red dot covered by a black dot-sized sticker
                m = (x**2 + y**2) <= (t.dot_diameter_mm / 2) ** 2
                a[m] = np.asarray(t.dot_bgr, np.float32)
            if occl == "left-half":
                a[x > 0.5 * t.pitch_mm] = np.float32(0.35)
            elif occl == "top-half":
                a[y > 0.5 * t.pitch_mm] = np.float32(0.35)
            return a

        return fn

    def render_side(self, side: str, plane: int, rng: np.random.Generator | None) -> np.ndarray:
        """BGR uint8 image of camera ``side`` with the target at ``plane``."""
        cam = self.rig.camera(side)
        T_cw = self.rig.T_cam_world(side)
        y = float(self.planes_y_mm[plane])
        T_ct = T_cw @ T_world_target(y)
        s = self.supersample
        x, yt, valid = intersect_plane(cam, T_ct, s)
        alb = self._albedo(plane)(x, yt)  # (H*s, W*s, 3), NaN off the sheet
        d = cam.ray_map(s)
        dn = np.linalg.norm(d, axis=2)
        n_cam = T_ct[:3, 2].astype(np.float32)
        cosang = np.abs(d @ n_cam) / dn
        # uneven light: brighter towards +x_t (a lamp on that side), and lens vignetting
        light = self.illumination * (1.0 + 0.012 * np.clip(x, -20, 20)) * cosang
        h, w = d.shape[:2]
        vv, uu = np.mgrid[0:h, 0:w].astype(np.float32)
        r2 = ((uu - w / 2) ** 2 + (vv - h / 2) ** 2) / float((w / 2) ** 2 + (h / 2) ** 2)
        light = light * (1.0 - 0.25 * r2)
        rad = alb * light[..., None]
        bg = np.float32(0.04)
        hit = valid[..., None] & np.isfinite(rad)
        rad = np.where(hit, rad, bg).astype(np.float32)
        rad = downsample(rad, s)
        # defocus from the distance of the target along the optical axis at the image centre
        zc = float(apply_T(T_ct, np.zeros(3))[2])
        sigma = self.rig.defocus_sigma_px(zc, side)
        return expose(rad, rng=rng, blur_sigma_px=sigma, full_well_e=12000.0, read_noise_dn=1.2)

    def truth(self, plane: int) -> dict:
        """Ground truth of ``plane`` (JSON-able): projected dot centres in view of each camera."""
        t = self.target
        y = float(self.planes_y_mm[plane])
        ab = t.indices()
        w = t.world_points(y, ab)
        uv_l, uv_r = self.rig.project(w)
        out = {"y_mm": y, "plane_index": int(plane), "T_world_target": T_world_target(y).tolist(),
               "pitch_mm": t.pitch_mm, "origin_hidden": plane in self.origin_hidden_planes,
               "occluded": self.occluded_planes.get(plane)}
        occl = self.occluded_planes.get(plane)
        keep = np.ones(len(ab), bool)
        if occl == "left-half":
            keep = ab[:, 0] * t.pitch_mm <= 0.5 * t.pitch_mm - t.dot_diameter_mm
        elif occl == "top-half":
            keep = ab[:, 1] * t.pitch_mm <= 0.5 * t.pitch_mm - t.dot_diameter_mm
        for side, uv in (("left", uv_l), ("right", uv_r)):
            W, H = self.rig.camera(side).size
            m = keep & (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
            out[f"dots_{side}"] = np.column_stack([ab[m], np.round(uv[m], 5)]).tolist()
            o = np.flatnonzero((ab[:, 0] == 0) & (ab[:, 1] == 0))[0]
            out[f"origin_{side}"] = uv[o].tolist() if (m[o] and plane not in self.origin_hidden_planes) else None
        return out

    def render_plane(self, plane: int) -> Frame:
        """The stereo pair of ``plane`` (Frame index = plane)."""
        return self._frame(int(plane), int(plane))

    def render(self, index: int) -> Frame:
        return self._frame(int(index), self.plane_of(index))

    def _frame(self, index: int, plane: int) -> Frame:
        rng_l = np.random.default_rng([self.seed, plane, 0]) if self.noise else None
        rng_r = np.random.default_rng([self.seed, plane, 1]) if self.noise else None
        left = self.render_side("left", plane, rng_l)
        right = self.render_side("right", plane, rng_r)
        y = float(self.planes_y_mm[plane])
        meta = {"scene": self.name, "source": f"sim:{self.name}", "stage_y_mm": y, "encoder_mm": y,
                "plane_index": int(plane), "truth": self.truth(plane)}
        return Frame(index=index, t_s=index / self.nominal_fps, image=left, right=right, meta=meta)

    # ------------------------------------------------------------------ validation
    def validation_points(self, n: int = 500, seed: int = 1, margin_px: float = 15.0,
                          pixel_noise_px: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Random world points inside the calibrated volume and their pixel pairs.

        Points are uniform in x in [-12, 12], z in [-15, 15] mm and y between the first and the
        last plane, kept when they project at least ``margin_px`` inside both images.
        Returns (xyz (n, 3) mm, uv_left (n, 2) px, uv_right (n, 2) px); ``pixel_noise_px``
        adds Gaussian noise to the pixels (a feature detector's error).
        """
        rng = np.random.default_rng(seed)
        ys = self.planes_y_mm
        out = []
        total = 0
        while total < n:
            m = max(4 * n, 1000)
            p = np.column_stack([rng.uniform(-12, 12, m), rng.uniform(ys[0], ys[-1], m), rng.uniform(-15, 15, m)])
            p = p[self.rig.in_view(p, margin_px)]
            out.append(p)
            total += len(p)
        xyz = np.concatenate(out)[:n]
        uv_l, uv_r = self.rig.project(xyz)
        if pixel_noise_px > 0:
            uv_l = uv_l + rng.normal(0, pixel_noise_px, uv_l.shape)
            uv_r = uv_r + rng.normal(0, pixel_noise_px, uv_r.shape)
        return xyz, uv_l, uv_r


@register_scene("dot-planes", "Dot-matrix target stepped through the stage planes (stereo pairs, truth)")
def make_dot_planes(seed: int = 0, **options) -> DotPlanesScene:
    """Dot-matrix target stepped through the stage planes, seen by the weld-pool stereo rig."""
    return DotPlanesScene(seed=seed, **options)
