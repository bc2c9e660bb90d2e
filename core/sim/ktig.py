"""Scene "ktig": the keyhole-TIG torch-camera view of paper 003, with ground truth per frame.

A camera fixed to the torch looks back and down at the front of the weld pool (as in the
paper's Fig. 3): the tungsten needle comes down from the top of the image, the arc hangs from
its tip as a bright bell, the keyhole pool lies around the torch axis and the 0.2 mm butt seam
runs from the bottom of the image up to the pool front, where molten metal fills the gap and
forms the concave feature the seam point is measured at (section 5).

Work frame (mm): torch axis at X = Y = 0, plate surface Z = 0, travel along -Y (the seam
ahead of the pool is at Y < 0), X lateral, **positive to the image right**. The camera has no
roll and sits in the plane X = 0, so the torch axis projects onto the column ``arc_u_px``
(= cx up to the tangential distortion).

The torch follows a programmed straight path while the seam lies at a small angle to it: the
programmed deviation (seam minus torch) goes linearly from ``dev_start_mm`` (+1.5) to
``dev_end_mm`` (-1.5) over ``travel_mm`` (250), as in the paper's experiment (section 6). A
virtual controller (core.sim.controller) may add a lateral torch correction at run time
(``set_torch_correction``), which closes the loop.

Ground truth (``frame.meta["truth"]``):
    deviation_mm            seam minus torch axis, lateral, at the seam point (where the seam
                            meets the pool, ``lookahead_mm`` ahead of the torch). The quantity
                            the image defines and the pipeline measures.
    deviation_at_torch_mm   the same at the torch axis (differs by the seam angle x look-ahead).
    seam_uv_px              the seam point (tip of the dark gap at the pool) in the image.
    arc_u_px                the torch axis column (arc centreline) in the image.
    seam_present            False in ``no_seam`` travel ranges (a fully filled / seamless plate).
    mm_per_px               lateral scale at the seam point (mm per image column).
    noise                   "gaussian" or "salt_pepper"; plus gap, brightness and pool values.

Each frame's random variation (arc brightness and wander, pool shape, gap, fill, noise level
and type, spatter) is drawn from ``default_rng((seed, index))``, so ``render(i)`` is
deterministic and random-access. The first ``startup_mm`` of travel simulate the unstable arc
after ignition (paper Fig. 20: high-frequency interference, arc wander, pool not settled).
"""
from __future__ import annotations

import threading
from dataclasses import dataclass

import cv2
import numpy as np

from core.camera import CameraModel, apply_T, invert_T, look_at
from core.frame import Frame
from core.sim.render import intersect_plane
from core.sim.scenes import register_scene

IMAGE_SIZE = (1280, 1024)


def ktig_camera(size: tuple[int, int] = IMAGE_SIZE) -> CameraModel:
    """The torch camera: 1280x1024 HDR-CMOS, 5.2 um pixels, 25 mm lens, mild distortion."""
    return CameraModel.from_sensor(
        25.0, 5.2, size, dist=np.array([-0.08, 0.12, 0.0004, -0.0003, 0.0]),
        principal_offset_px=(6.5, -4.0), camera_id="sim-ktig-cam",
    )


def ktig_T_cam_work(distance_mm: float = 111.2, elevation_deg: float = 40.0,
                    target_y_mm: float = -3.0) -> np.ndarray:
    """Camera pose: ``distance_mm`` from the point (0, target_y, 0) ahead of the torch, looking
    back at it from ``elevation_deg`` above the plate. About 0.023 mm/px laterally at the pool
    front (the paper's scale)."""
    el = np.radians(elevation_deg)
    tgt = np.array([0.0, target_y_mm, 0.0])
    eye = tgt + np.array([0.0, -distance_mm * np.cos(el), distance_mm * np.sin(el)])
    return invert_T(look_at(eye, tgt, (0, 0, 1)))


def _project(camera: CameraModel, T_cam_work: np.ndarray, p_work) -> np.ndarray:
    pc = apply_T(T_cam_work, np.asarray(p_work, float).reshape(1, 3))
    return camera.project(pc)[0]


def _compute_geometry(cam: CameraModel, T: np.ndarray) -> dict:
    """Static per-pixel layers of the torch camera view (see KtigScene)."""
    g: dict = {}
    x, y, valid = intersect_plane(cam, T, 1)
    X = np.where(valid, x, 0).astype(np.float32)
    Y = np.where(valid, y, 0).astype(np.float32)
    h, w = X.shape
    g["X"], g["Y"] = X, Y
    # lateral and along-travel footprint of a pixel on the plate (mm per px)
    g["dXdu"] = np.abs(np.gradient(X, axis=1)).astype(np.float32) + 1e-6
    g["dYdv"] = np.abs(np.gradient(Y, axis=0)).astype(np.float32) + 1e-6
    g["illum"] = (0.07 + 0.30 / (1.0 + (X ** 2 + Y ** 2) / 36.0)).astype(np.float32)
    g["uv_torch_plate"] = _project(cam, T, [0.0, 0.0, 0.0])
    g["uv_tip_nominal"] = _project(cam, T, [0.0, 0.0, 2.2])
    g["arc_u_px"] = float(g["uv_torch_plate"][0])
    # image scale of the torch axis (px per mm of height) and lateral (px per mm) near the tip
    g["px_per_mm_z"] = float(_project(cam, T, [0, 0, 0])[1] - _project(cam, T, [0, 0, 1.0])[1])
    g["px_per_mm_x"] = float(_project(cam, T, [1.0, 0, 2.0])[0] - _project(cam, T, [0, 0, 2.0])[0])
    # streak texture of the ground plate surface (along travel) as a function of plate X
    trng = np.random.default_rng(9001)
    n = 24000  # 0.0025 mm steps over +/- 30 mm
    tex = cv2.GaussianBlur(trng.standard_normal(n).astype(np.float32).reshape(1, -1), (0, 0), 3.0).ravel()
    tex2 = cv2.GaussianBlur(trng.standard_normal(n).astype(np.float32).reshape(1, -1), (0, 0), 40.0).ravel()
    g["_streak"] = (0.6 * tex / tex.std() + 0.4 * tex2 / tex2.std()).astype(np.float32) * 0.035
    g["_streak_step"] = 60.0 / n
    g["_streak_base"] = ((X + 30.0) / np.float32(g["_streak_step"])).astype(np.int32)
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    g["_uu"], g["_vv"] = uu, vv
    g["_row_ymin"], g["_row_ymax"] = Y.min(axis=1), Y.max(axis=1)
    # a bank of white Gaussian noise; each frame takes a random contiguous slice of it
    g["_noise_bank"] = np.random.default_rng(4242).standard_normal(h * w * 3, dtype=np.float32)
    return g


@dataclass
class FrameParams:
    """The random draw of one frame (all mm / relative radiance / px)."""

    arc_gain: float
    arc_wander_px: float
    arc_width: float
    pool_a: float
    pool_front: float
    pool_back: float
    wobble: np.ndarray
    gap_mm: float
    fill_mm: float
    taper_mm: float
    taper_pow: float
    dimple_mm: float
    plate_gain: float
    noise: str
    read_sigma_dn: float
    sp_fraction: float
    banding_dn: float
    blur_px: float
    n_spatter: int


class KtigScene:
    """Keyhole-TIG torch camera along a programmed torch path (see the module docstring).

    Args:
        seed: random seed of the per-frame variation.
        fps: frame rate; travel per frame = ``speed_mm_s / fps``.
        speed_mm_s: travel speed (5 mm/s = 300 mm/min, a K-TIG speed).
        travel_mm: length of the path; ``n_frames = travel_mm / speed_mm_s * fps``.
        dev_start_mm, dev_end_mm: programmed deviation (seam minus torch) at start and end.
        gap_mm: nominal seam gap (0.2 mm in the paper).
        current_a: welding current; the arc brightness scales with it (500 A in the paper).
        startup_mm: the unstable first part of the travel (arc ignition).
        no_seam: travel ranges [(from_mm, to_mm), ...] with no seam visible.
        vary: per-frame variation on (False: every draw at its nominal value, still noisy).
        gap_range_mm: when given, each frame's gap is drawn uniformly from this range instead
            of around ``gap_mm`` (training data: the three seam-width types of Fig. 12).
        noise_scale: multiplies the sensor noise levels.
    """

    name = "ktig"

    def __init__(self, seed: int = 0, fps: float = 15.0, speed_mm_s: float = 5.0, travel_mm: float = 250.0,
                 dev_start_mm: float = 1.5, dev_end_mm: float = -1.5, gap_mm: float = 0.2,
                 current_a: float = 500.0, startup_mm: float = 20.0,
                 no_seam: tuple[tuple[float, float], ...] | list = (), vary: bool = True,
                 gap_range_mm: tuple[float, float] | None = None, noise_scale: float = 1.0,
                 salt_pepper_probability: float = 0.03) -> None:
        self.seed = int(seed)
        self.nominal_fps = float(fps)
        self.speed_mm_s = float(speed_mm_s)
        self.travel_mm = float(travel_mm)
        self.dev_start_mm = float(dev_start_mm)
        self.dev_end_mm = float(dev_end_mm)
        self.gap_mm = float(gap_mm)
        self.current_a = float(current_a)
        self.startup_mm = float(startup_mm)
        self.no_seam = [tuple(map(float, r)) for r in no_seam]
        self.vary = bool(vary)
        self.gap_range_mm = gap_range_mm
        self.noise_scale = float(noise_scale)
        self.salt_pepper_probability = float(salt_pepper_probability)
        self.n_frames = max(1, int(round(self.travel_mm / self.speed_mm_s * self.nominal_fps)))
        self.camera = ktig_camera()
        self.T_cam_work = ktig_T_cam_work()
        # the plates' cut edges: lateral roughness of each gap edge along the seam (mm), fixed to
        # the plates (a function of the path position), and the high-low glint of each edge
        erng = np.random.default_rng((self.seed, 99))
        n = int(self.travel_mm / 0.01) + 4000
        self._edge_step = 0.01
        self._edge_rough = [
            (cv2.GaussianBlur(erng.standard_normal(n).astype(np.float32).reshape(1, -1), (0, 0), 30.0).ravel())
            for _ in range(2)]
        self._edge_rough = [r / max(float(r.std()), 1e-9) * np.float32(0.008) for r in self._edge_rough]
        self._edge_glint = erng.uniform(0.04, 0.16, 2)
        self._lock = threading.Lock()
        self._correction_mm = 0.0
        self._setup_geometry()

    # ------------------------------------------------------------------ closed loop
    def set_torch_correction(self, mm: float) -> None:
        """Lateral torch correction applied by the (virtual) controller, + = to the image right."""
        with self._lock:
            self._correction_mm = float(mm)

    @property
    def torch_correction_mm(self) -> float:
        with self._lock:
            return self._correction_mm

    # ------------------------------------------------------------------ geometry
    _GEOMETRY: dict = {}

    def _setup_geometry(self) -> None:
        """Per-pixel plate coordinates and the static layers, shared by every scene instance
        (the camera and its pose are fixed), so building a scene is cheap after the first."""
        key = (self.camera.K.tobytes(), self.camera.dist.tobytes(), self.T_cam_work.tobytes())
        geo = KtigScene._GEOMETRY.get(key)
        if geo is None:
            geo = _compute_geometry(self.camera, self.T_cam_work)
            KtigScene._GEOMETRY.clear()
            KtigScene._GEOMETRY[key] = geo
        self.__dict__.update(geo)

    def project(self, p_work) -> np.ndarray:
        """Image point (u, v) px of a work-frame point (mm)."""
        return _project(self.camera, self.T_cam_work, p_work)

    def travel_at(self, index: int) -> float:
        """Travel position (mm along the path) of frame ``index``."""
        return (index % self.n_frames) * self.speed_mm_s / self.nominal_fps

    def programmed_deviation(self, s_mm) -> np.ndarray:
        """Seam minus programmed torch path (mm) at travel position ``s_mm``."""
        s = np.asarray(s_mm, float)
        return self.dev_start_mm + (self.dev_end_mm - self.dev_start_mm) * s / self.travel_mm

    def seam_present(self, s_mm: float) -> bool:
        return not any(a <= s_mm <= b for a, b in self.no_seam)

    # ------------------------------------------------------------------ per-frame draw
    def _startup(self, s_mm: float) -> float:
        if self.startup_mm <= 0:
            return 0.0
        return float(np.clip(1.0 - s_mm / self.startup_mm, 0.0, 1.0)) ** 1.5

    def draw(self, index: int) -> FrameParams:
        rng = np.random.default_rng((self.seed, int(index), 7))
        s = self.travel_at(index)
        st = self._startup(s)
        v = 1.0 if self.vary else 0.0
        cur = self.current_a / 500.0
        if self.gap_range_mm is not None:
            gap = float(rng.uniform(*self.gap_range_mm))
        else:
            slow = 0.08 * np.sin(2 * np.pi * s / 61.0 + self.seed)  # slow gap variation along the seam
            gap = self.gap_mm * (1.0 + v * (slow + 0.04 * rng.standard_normal()))
        sp = rng.random() < (self.salt_pepper_probability * v + 0.6 * st)
        return FrameParams(
            arc_gain=float(1.45 * cur * (1.0 + v * 0.10 * rng.standard_normal() + st * 0.3 * rng.standard_normal())),
            arc_wander_px=float(v * 0.15 * rng.standard_normal() + st * 1.2 * rng.standard_normal()),
            arc_width=float(1.0 + v * 0.08 * rng.standard_normal()),
            pool_a=float(4.0 * (1.0 + v * 0.06 * rng.standard_normal()) * (1.0 - 0.25 * st)),
            pool_front=float(3.6 * (1.0 + v * 0.07 * rng.standard_normal()) * (1.0 - 0.3 * st)),
            pool_back=float(9.0 * (1.0 + v * 0.08 * rng.standard_normal())),
            wobble=(v * 0.025 + st * 0.06) * rng.standard_normal(6),
            gap_mm=float(max(gap, 0.05)),
            fill_mm=float(max(0.03, 0.12 + v * 0.04 * rng.standard_normal())),
            taper_mm=float(max(0.08, 0.25 * (1.0 + v * 0.3 * rng.standard_normal()))),
            taper_pow=float(np.clip(0.6 + v * 0.2 * rng.standard_normal(), 0.3, 1.0)),
            dimple_mm=float(max(0.0, 0.15 + v * 0.05 * rng.standard_normal())),
            plate_gain=float(1.0 + v * 0.10 * rng.standard_normal()),
            noise="salt_pepper" if sp else "gaussian",
            read_sigma_dn=float(self.noise_scale * (2.5 + v * abs(1.2 * rng.standard_normal()) + 4.0 * st)),
            sp_fraction=float(self.noise_scale * rng.uniform(0.002, 0.01)) if sp else 0.0,
            banding_dn=float(18.0 * st * rng.random()),
            blur_px=float(0.7 + v * 0.15 * rng.random()),
            n_spatter=int(rng.poisson(1.5 * v + 6 * st)),
        )

    # ------------------------------------------------------------------ rendering
    def _pool_front(self, X: np.ndarray, p: FrameParams, xs: float) -> np.ndarray:
        """Y of the pool's front edge (mm, < 0) at lateral X, with its wobble and the concave
        dimple where the seam meets it (molten metal drawn into the gap)."""
        xa = np.clip(X / p.pool_a, -1.0, 1.0)
        th = np.arcsin(xa)
        wob = sum(p.wobble[k] * np.cos((k + 1) * th + k) for k in range(len(p.wobble)))
        yf = -p.pool_front * np.sqrt(np.clip(1.0 - xa ** 2, 0.0, 1.0)) * (1.0 + wob)
        if p.dimple_mm > 0 and np.isfinite(xs):
            yf = yf + p.dimple_mm * np.exp(-(((X - xs) / (1.6 * p.gap_mm + 0.05)) ** 2))
        return yf

    def render(self, index: int) -> Frame:
        index = int(index)
        p = self.draw(index)
        rng = np.random.default_rng((self.seed, index, 11))
        s = self.travel_at(index)
        corr = self.torch_correction_mm
        present = self.seam_present(s)
        X, Y = self.X, self.Y
        h, w = X.shape

        # --- seam position in the torch frame: a point at plate Y is reached after travelling -Y
        def xs_of(yy):
            return self.programmed_deviation(s - yy) - corr

        xs0 = float(xs_of(0.0))
        # the seam meets the pool front; iterate the meeting Y (the seam is nearly parallel to Y)
        y_edge = float(self._pool_front(np.array([xs0]), p, xs0)[0])
        xs_edge = float(xs_of(y_edge))
        y_edge = float(self._pool_front(np.array([xs_edge]), p, xs_edge)[0])
        y_tip = y_edge - p.fill_mm
        xs_tip = float(xs_of(y_tip))

        # --- plate: arc illumination x ground-surface streaks (fixed to the plates, i.e. to the seam)
        off = int(round(xs0 / self._streak_step))
        k = self._streak_base - np.int32(off)
        np.clip(k, 0, len(self._streak) - 1, out=k)
        tex = self._streak[k]
        tex += np.float32(1.0)
        tex *= self.illum
        tex *= np.float32(p.plate_gain)
        rad = tex

        uc = self.arc_u_px
        half = int(p.pool_a * 1.1 / 0.02) + 10
        c0, c1 = max(0, int(uc - half)), min(w, int(uc + half))
        # --- solidified bead behind the pool (top of the image, behind the needle)
        rows = np.where(self._row_ymax > 0)[0]
        b1 = int(rows.max()) + 1 if len(rows) else 0
        Xs, Ys = X[:b1, c0:c1], Y[:b1, c0:c1]
        bead = (Ys > 0) & (np.abs(Xs) < 0.85 * p.pool_a)
        rip = 0.30 + 0.05 * np.sin(2 * np.pi * (Ys + 0.15 * Xs ** 2) / 0.7 + s * 2 * np.pi / 0.7)
        rad[:b1, c0:c1] = np.where(bead, rip.astype(np.float32), rad[:b1, c0:c1])

        # --- keyhole pool (sub-window around it)
        rows = np.where((self._row_ymin < p.pool_back + 1) & (self._row_ymax > -p.pool_front - 1.5))[0]
        r0, r1 = int(rows.min()), int(rows.max()) + 1
        Xs, Ys = X[r0:r1, c0:c1], Y[r0:r1, c0:c1]
        yf = self._pool_front(Xs, p, xs_edge if present else np.nan)
        xa = np.clip(Xs / p.pool_a, -1.0, 1.0)
        yb = p.pool_back * np.sqrt(np.clip(1.0 - xa ** 2, 0.0, 1.0))
        dyv = self.dYdv[r0:r1, c0:c1]
        cov = (np.clip((Ys - yf) / dyv + 0.5, 0, 1) * np.clip((yb - Ys) / dyv + 0.5, 0, 1)
               * np.clip((p.pool_a - np.abs(Xs)) / self.dXdu[r0:r1, c0:c1] + 0.5, 0, 1)).astype(np.float32)
        rr = np.sqrt(Xs ** 2 + Ys ** 2)
        pool_rad = (0.44 + 0.10 * np.exp(-rr ** 2 / 6.0) + 0.025 * np.sin(rr * 7.0 - s * 3.1)).astype(np.float32)
        sub = rad[r0:r1, c0:c1]
        rad[r0:r1, c0:c1] = sub * (1 - cov) + pool_rad * cov

        # --- the seam gap, ending in a tip where molten metal fills it (sub-window along the seam)
        if present:
            v_tip = float(self.project([xs_tip, y_tip, 0.0])[1])
            rs0 = max(0, int(v_tip) - 12)
            u_lo = min(self.project([xs_of(-30.0), -30.0, 0.0])[0], self.project([xs_tip, y_tip, 0.0])[0])
            u_hi = max(self.project([xs_of(-30.0), -30.0, 0.0])[0], self.project([xs_tip, y_tip, 0.0])[0])
            gpx = p.gap_mm / 0.02
            cs0, cs1 = max(0, int(u_lo - 2 * gpx - 8)), min(w, int(u_hi + 2 * gpx + 8))
            Xs, Ys = X[rs0:, cs0:cs1], Y[rs0:, cs0:cs1]
            xline = xs_of(Ys).astype(np.float32)
            rel = Xs - xline
            d = np.abs(rel)
            frac = np.clip((y_tip - Ys) / p.taper_mm, 0.0, 1.0) ** p.taper_pow
            half_w = np.float32(p.gap_mm / 2) * frac
            dxu = self.dXdu[rs0:, cs0:cs1]
            ke = np.clip(((s + 20.0 - Ys) / self._edge_step).astype(np.int32), 0, len(self._edge_rough[0]) - 1)
            e_left = -half_w + self._edge_rough[0][ke]
            e_right = half_w + self._edge_rough[1][ke]
            gap_cov = (np.clip((rel - e_left) / dxu + 0.5, 0, 1) * np.clip((e_right - rel) / dxu + 0.5, 0, 1)
                       * (Ys < y_tip))
            # the two plate edges catch a little arc light (a glint along each edge; unequal when
            # the plates are not flush)
            gl, gr = self._edge_glint
            glint = (gl * np.exp(-(((e_left - rel - 0.03) / 0.03) ** 2))
                     + gr * np.exp(-(((rel - e_right - 0.03) / 0.03) ** 2))) * (Ys < y_tip)
            # molten tongue between the tip and the pool edge
            tongue = np.clip((0.8 * p.gap_mm - d) / dxu + 0.5, 0, 1) * (Ys >= y_tip) * (Ys < y_edge + 0.05)
            sub = rad[rs0:, cs0:cs1]
            sub = sub * (1 + glint.astype(np.float32))
            sub = sub * (1 - 0.85 * gap_cov.astype(np.float32))
            sub = sub * (1 - tongue) + 0.42 * tongue
            rad[rs0:, cs0:cs1] = sub.astype(np.float32)

        # --- tungsten needle and arc (image space, symmetric about the torch axis column)
        u_axis = self.arc_u_px
        u_arc = u_axis + p.arc_wander_px
        v_plate = float(self.uv_torch_plate[1])
        v_tip = float(self.uv_tip_nominal[1])
        ra0, ra1 = 0, int(v_plate + 0.9 * (v_plate - v_tip))
        ca0, ca1 = max(0, int(u_axis - 260)), min(w, int(u_axis + 260))
        uu = self._uu[ra0:ra1, ca0:ca1]
        vv = self._vv[ra0:ra1, ca0:ca1]
        sub = rad[ra0:ra1, ca0:ca1]
        du = uu - np.float32(u_axis)
        # needle: 4.8 mm rod with a 60 degree cone; hot (bright) near the tip
        rod_half = 2.4 * self.px_per_mm_x
        cone_half = np.clip((v_tip - vv) * 0.577 * self.px_per_mm_x / self.px_per_mm_z, 0, rod_half)
        ncov = np.clip(cone_half - np.abs(du) + 0.5, 0, 1) * (vv < v_tip)
        hot = 0.30 + 0.45 * np.exp(-np.clip(v_tip - vv, 0, None) / 60.0)
        sub = sub * (1 - ncov) + hot.astype(np.float32) * ncov
        # arc: bell from the tip to the plate; width grows as sqrt of the distance below the tip
        sfrac = (vv - v_tip) / (v_plate - v_tip)
        width = (14.0 + 95.0 * np.sqrt(np.clip(sfrac, 0, None))) * p.arc_width
        env = np.where(sfrac < 0, np.exp(-(sfrac / 0.18) ** 2),
                       np.where(sfrac > 1, np.exp(-((sfrac - 1) / 0.22) ** 2), 1.0))
        arc = p.arc_gain * env * np.exp(-((uu - np.float32(u_arc)) / width) ** 2)
        sub = sub + arc.astype(np.float32)
        rad[ra0:ra1, ca0:ca1] = sub

        # --- glare: arc light reflected by the plate near the pool, drifting patches
        for _ in range(int(rng.poisson(1.2 * (1.0 if self.vary else 0.0)))):
            gu = rng.uniform(uc - 260, uc + 260)
            gv = rng.uniform(float(self.uv_torch_plate[1]) + 60, float(self.uv_torch_plate[1]) + 320)
            sg = rng.uniform(8, 30)
            amp = rng.uniform(0.05, 0.22)
            g0, g1 = max(0, int(gv - 3 * sg)), min(h, int(gv + 3 * sg) + 1)
            q0, q1 = max(0, int(gu - 3 * sg)), min(w, int(gu + 3 * sg) + 1)
            gy, gx = np.mgrid[g0:g1, q0:q1].astype(np.float32)
            rad[g0:g1, q0:q1] += amp * np.exp(-((gx - gu) ** 2 + ((gy - gv) * 1.8) ** 2) / (2 * sg * sg))

        # --- spatter: small bright streaks anywhere
        for _ in range(p.n_spatter):
            cu, cv = rng.uniform(0, w), rng.uniform(0, h)
            ang, ln = rng.uniform(0, np.pi), rng.uniform(3, 25)
            p1 = (int(cu), int(cv))
            p2 = (int(cu + ln * np.cos(ang)), int(cv + ln * np.sin(ang)))
            cv2.line(rad, p1, p2, float(rng.uniform(0.6, 1.2)), int(rng.integers(1, 3)), cv2.LINE_AA)

        # --- sensor: optics blur, read noise, HF banding, salt & pepper, 8-bit
        img = cv2.GaussianBlur(rad, (0, 0), p.blur_px)
        dn = img
        dn *= np.float32(255.0)
        start = int(rng.integers(0, self._noise_bank.size - h * w))
        noise = self._noise_bank[start:start + h * w].reshape(h, w)
        dn += noise * np.float32(p.read_sigma_dn) + np.float32(2.0)
        if p.banding_dn > 0:
            band = rng.standard_normal(h).astype(np.float32) * np.float32(p.banding_dn)
            band *= rng.random(h) < 0.2
            dn += band[:, None]
        out = np.clip(dn, 0, 255).astype(np.uint8)
        if p.sp_fraction > 0:
            n = int(p.sp_fraction * h * w)
            idx = rng.integers(0, h * w, n)
            out.reshape(-1)[idx] = np.where(rng.random(n) < 0.5, 0, 255).astype(np.uint8)

        uv_seam = self.project([xs_tip, y_tip, 0.0])
        mm_per_px = float(1.0 / (self.project([xs_tip + 0.5, y_tip, 0.0])[0]
                                 - self.project([xs_tip - 0.5, y_tip, 0.0])[0]))
        truth = {
            "deviation_mm": xs_tip if present else None,
            "deviation_at_torch_mm": xs0 if present else None,
            "programmed_deviation_mm": float(self.programmed_deviation(s)),
            "torch_correction_mm": corr,
            "seam_present": present,
            "seam_uv_px": [float(uv_seam[0]), float(uv_seam[1])] if present else None,
            "arc_u_px": self.arc_u_px,
            "lookahead_mm": float(-y_tip),
            "mm_per_px": mm_per_px,
            "gap_mm": p.gap_mm,
            "arc_gain": p.arc_gain,
            "noise": p.noise,
            "startup": s < self.startup_mm,
        }
        meta = {"scene": self.name, "encoder_mm": s, "truth": truth}
        return Frame(index, index / self.nominal_fps, out, meta=meta)


@register_scene("ktig", "Keyhole-TIG torch camera: needle, arc, keyhole pool and 0.2 mm seam (paper 003)")
def make_ktig(seed: int = 0, **options) -> KtigScene:
    """Keyhole-TIG torch camera: needle, arc, keyhole pool and 0.2 mm seam (paper 003)."""
    return KtigScene(seed=seed, **options)
