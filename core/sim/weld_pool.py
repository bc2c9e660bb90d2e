"""Simulated GMAW weld pool under the arc, seen by the stereo rig of paper 002 (scene "pool").

World frame = the rig's preset frame (``core.sim.stereo_rig``): z up, the plate surface at
z = 0, the welding direction along x (the torch is fixed; the workpiece moves towards -x, so
the pool's leading edge points to +x), the weld centre line is y = y_c. Units mm, s.

The pool surface is a height field z = h(x, y, t) (``WeldPoolScene.height``):

* footprint: a tear-drop ellipse with front semi-axis ``a_front``, rear semi-axis ``a_rear``
  and half-width ``b`` about the centre (x_c, y_c); rho^2 = (x'/a)^2 + (y'/b)^2;
* inside (rho < 1): ``-D (1 - rho^2)^2`` (depressed by the arc pressure, C1 at the rim) plus
  the rising solidified bead towards the rear, plus a standing surface oscillation
  (``osc_amp_mm`` at ``osc_hz``); D, a and b vary slowly over the weld;
* outside: the plate (z = 0) ahead and beside the pool, the bead crown behind it.

The surface is symmetric about y = y_c (the symmetric completion of section 7.1 is exact for
the truth). What the cameras see, in colour (BGR): the glowing molten pool with floating
oxide particles (dark slag islands and bright oxides, advected by the flow) and a faint
micro-texture; the pool rim; the cooler plate and bead with mill-scale texture lit by the arc;
specular highlights of the arc on the liquid surface (view dependent, so the two cameras see
them in different places); the arc column glare (a 3-D glow around the arc axis) and the
wire; spatter droplets in flight above the pool (real 3-D points, off the surface); and the
tracer particles of section 7.2 floating on the surface at known positions and heights.

Ground truth per frame (``frame.meta["truth"]``): the pool parameters, width/length/depth,
the lowest point (pool centre), the tracer positions (x, y, z) and the spatter positions.
``WeldPoolScene.height(x, y, index)`` is the surface function itself.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import cv2
import numpy as np

from core.camera import apply_T
from core.frame import Frame
from core.sim.render import downsample, heightfield_normals, intersect_heightfield
from core.sim.scenes import register_scene
from core.sim.sensor import expose
from core.sim.stereo_rig import StereoRig, default_rig

#: Frame rate of the paper's cameras (frames/s).
POOL_FPS = 200.0


@dataclass
class PoolShape:
    """Geometry of the pool at one instant (mm)."""

    x_c: float = -1.0          #: footprint centre along the weld (mm)
    y_c: float = 0.0           #: weld centre line (mm)
    a_front: float = 4.5       #: centre -> leading edge (mm)
    a_rear: float = 7.5        #: centre -> trailing edge (mm)
    b: float = 4.2             #: half-width (mm)
    depth: float = 1.35        #: depression of the bowl term (mm, positive = down)
    bead_mm: float = 0.55      #: crown height of the solidified bead behind the pool (mm)
    osc_amp_mm: float = 0.03   #: amplitude of the surface oscillation (mm)
    osc_hz: float = 95.0       #: oscillation frequency (Hz)

    @property
    def width_mm(self) -> float:
        return 2.0 * self.b

    @property
    def length_mm(self) -> float:
        return self.a_front + self.a_rear


@dataclass
class PoolAppearance:
    """Radiance levels (1.0 = sensor saturation) and feature densities."""

    pool_bgr: tuple[float, float, float] = (0.10, 0.36, 0.62)   #: molten pool glow at the centre
    plate_bgr: tuple[float, float, float] = (0.13, 0.16, 0.20)  #: lit plate next to the pool
    oxide_per_mm2: float = 3.2        #: floating oxide particles per mm^2 of pool
    oxide_radius_mm: tuple[float, float] = (0.06, 0.2)
    bright_oxide_fraction: float = 0.3
    micro_texture: float = 0.18       #: relative amplitude of the pool's faint texture
    plate_texture: float = 0.35       #: relative amplitude of the plate's mill-scale texture
    specular: float = 2.5             #: peak radiance of the arc's reflection (saturates)
    specular_exponent: float = 300.0
    arc_core: float = 5.0             #: peak radiance of the arc column
    arc_sigma_mm: float = 0.4        #: radius of the arc core
    arc_halo: float = 0.3            #: radiance of the wide glare halo
    spatter_per_frame: tuple[int, int] = (4, 12)
    tracers: int = 3
    tracer_radius_mm: float = 0.3


@dataclass
class WeldPoolScene:
    """The scene "pool": render(index) -> stereo Frame with ground truth (see module doc)."""

    seed: int = 0
    rig: StereoRig = field(default_factory=default_rig)
    shape: PoolShape = field(default_factory=PoolShape)
    look: PoolAppearance = field(default_factory=PoolAppearance)
    supersample: int = 1           #: sub-pixel samples per axis (the benchmark uses 2)
    noise: bool = True
    texture: bool = True          #: False: a pool without oxides, tracers or plate texture
    glare: bool = True            #: arc column, halo and specular highlights
    spatter: bool = True
    travel_mm_s: float = 10.0     #: welding speed (0.6 m/min)
    arc_offset_mm: float = 1.6    #: arc axis ahead of the footprint centre (mm, +x)
    name: str = "pool"
    nominal_fps: float = POOL_FPS

    def __post_init__(self) -> None:
        rng = np.random.default_rng(self.seed)
        # Texture rasters in the world x-y plane (static; the plate one slides with travel).
        self._tex_res = 0.025  # mm per texel
        self._x0, self._x1, self._y0, self._y1 = -22.0, 22.0, -14.0, 14.0
        nx = int(round((self._x1 - self._x0) / self._tex_res))
        ny = int(round((self._y1 - self._y0) / self._tex_res))
        self._plate_tex = _noise_texture(rng, (ny, nx), (2.0, 5.0, 14.0), (0.5, 0.35, 0.15))
        self._pool_tex = _noise_texture(rng, (ny, nx), (3.0, 8.0), (0.6, 0.4))
        # Floating particles: fixed population in pool-normalised polar coordinates.
        area = np.pi * self.shape.b * 0.5 * (self.shape.a_front + self.shape.a_rear)
        n_ox = int(self.look.oxide_per_mm2 * area)
        self._ox_rho = np.sqrt(rng.uniform(0.0, 0.94**2, n_ox))
        self._ox_phi = rng.uniform(0, 2 * np.pi, n_ox)
        self._ox_r = rng.uniform(*self.look.oxide_radius_mm, n_ox)
        self._ox_bright = rng.random(n_ox) < self.look.bright_oxide_fraction
        self._ox_shade = rng.uniform(0.15, 0.45, n_ox)
        self._ox_omega = rng.uniform(0.6, 1.6, n_ox) * np.where(rng.random(n_ox) < 0.5, 1, -1)

    # ------------------------------------------------------------------ geometry (truth)
    def shape_at(self, index: int) -> PoolShape:
        """The pool geometry at frame ``index`` (slow variation of size and depth over the weld)."""
        t = index / self.nominal_fps
        s = self.shape
        k = 1.0 + 0.05 * np.sin(2 * np.pi * t / 1.9 + 0.3)
        kd = 1.0 + 0.07 * np.sin(2 * np.pi * t / 1.3 + 1.1)
        return replace(s, a_front=s.a_front * k, a_rear=s.a_rear * k, b=s.b * (1 + 0.6 * (k - 1)),
                       depth=s.depth * kd)

    def height(self, x: np.ndarray, y: np.ndarray, index: int = 0) -> np.ndarray:
        """Surface height z = h(x, y) (mm) of the plate, pool and bead at frame ``index``."""
        return _height(self.shape_at(index), np.asarray(x), np.asarray(y), index / self.nominal_fps)

    def arc_xy(self, index: int = 0) -> tuple[float, float]:
        s = self.shape_at(index)
        return (s.x_c + self.arc_offset_mm, s.y_c)

    def lowest_point(self, index: int = 0, step_mm: float = 0.01) -> np.ndarray:
        """The pool centre of section 7.1: the lowest point of the true surface (x, y, z) mm."""
        s = self.shape_at(index)
        xs = np.arange(s.x_c - s.a_rear, s.x_c + s.a_front, step_mm)
        ys = np.arange(s.y_c - s.b, s.y_c + s.b, step_mm)
        X, Y = np.meshgrid(xs, ys)
        Z = self.height(X, Y, index)
        i = np.unravel_index(np.argmin(Z), Z.shape)
        return np.array([X[i], Y[i], Z[i]])

    def tracers(self, index: int = 0) -> np.ndarray:
        """(K, 3) tracer particle centres on the surface (mm): known positions and heights."""
        if not self.texture or self.look.tracers <= 0:
            return np.zeros((0, 3))
        s = self.shape_at(index)
        t = index / self.nominal_fps
        k = np.arange(self.look.tracers)
        rng = np.random.default_rng(self.seed * 7919 + 17)
        # Deep in the pool, in its rear half (behind the arc), like the paper's tracers (z ~ -1.2
        # to -1.4 mm); they drift slowly with the flow.
        # (embedded in separate blind holes: spread over the rear half, well apart)
        n = len(k)
        rho0 = rng.uniform(0.15, 0.4, n)
        span = np.deg2rad(140.0)
        phi0 = np.deg2rad(110.0) + (k + 0.5) / n * span + rng.uniform(-0.25, 0.25, n) * span / n
        phi = phi0 + 0.25 * np.sin(2 * np.pi * t / 0.9 + k)
        x, y = _polar_to_xy(s, rho0, phi)
        return np.column_stack([x, y, self.height(x, y, index)])

    def spatter_points(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """(M, 3) spatter droplet centres (mm) and (M,) radii (mm) in flight at ``index``."""
        if not self.spatter:
            return np.zeros((0, 3)), np.zeros(0)
        rng = np.random.default_rng([self.seed, index, 99])
        m = int(rng.integers(*self.look.spatter_per_frame))
        xa, ya = self.arc_xy(index)
        ang = rng.uniform(0, 2 * np.pi, m)
        r = rng.uniform(1.0, 9.0, m)
        p = np.column_stack([xa + r * np.cos(ang), ya + r * np.sin(ang) * 0.8, rng.uniform(0.6, 7.0, m)])
        return p, rng.uniform(0.08, 0.2, m)

    def truth(self, index: int = 0) -> dict:
        s = self.shape_at(index)
        sp, sr = self.spatter_points(index)
        return {
            "scene": "pool",
            "shape": asdict(s),
            "width_mm": s.width_mm,
            "length_mm": s.length_mm,
            "depth_mm": float(-self.lowest_point(index)[2]),
            "plate_z_mm": 0.0,
            "centre_mm": self.lowest_point(index).tolist(),
            "symmetry_y_mm": s.y_c,
            "arc_xy_mm": list(self.arc_xy(index)),
            "tracers_mm": self.tracers(index).tolist(),
            "spatter_mm": sp.tolist(),
            "spatter_radius_mm": sr.tolist(),
            "t_s": index / self.nominal_fps,
        }

    # ------------------------------------------------------------------ rendering
    def render(self, index: int = 0) -> Frame:
        """The synchronised colour pair at ``index`` (left in ``image``, right in ``right``)."""
        imgs = [self._render_view(side, index) for side in ("left", "right")]
        return Frame(index=index, t_s=index / self.nominal_fps, image=imgs[0], right=imgs[1],
                     meta={"source": "sim", "scene": "pool", "rig": self.rig.name,
                           "truth": self.truth(index)})

    def _render_view(self, side: str, index: int) -> np.ndarray:
        cam = self.rig.camera(side)
        T_cam_world = self.rig.T_cam_world(side)
        ss = self.supersample
        t = index / self.nominal_fps
        s = self.shape_at(index)

        def hfun(x: np.ndarray, y: np.ndarray) -> np.ndarray:
            return _height(s, x, y, t)

        p, valid = intersect_heightfield(cam, T_cam_world, hfun, ss, z_guess=-0.3, iterations=10)
        x, y = p[..., 0], p[..., 1]
        rho2 = _rho2(s, x, y)
        inside = rho2 < 1.0
        # --- textures sampled at the hit points
        plate_tex = self._sample(self._plate_tex, x + self.travel_mm_s * t, y)
        pool_tex = self._sample(self._pool_tex, x, y)
        ox_col, ox_alpha = self._particles(s, index, x, y)
        # --- plate and bead: lit by the arc (falls off with distance), mill-scale texture
        xa, ya = self.arc_xy(index)
        r2 = (x - xa) ** 2 + (y - ya) ** 2
        lit = 1.0 / (1.0 + r2 / 60.0)
        plate_bgr = np.asarray(self.look.plate_bgr, np.float32)
        tex_p = (1.0 + self.look.plate_texture * plate_tex) if self.texture else 1.0
        rad = (lit * tex_p)[..., None] * plate_bgr
        # --- molten pool: hotter towards the arc, faint micro-texture, then the particles
        hot = np.clip(1.0 - 0.55 * rho2, 0, 1) * (0.85 + 0.15 / (1.0 + r2 / 4.0))
        tex_q = (1.0 + self.look.micro_texture * pool_tex) if self.texture else 1.0
        pool = (hot * tex_q)[..., None] * np.asarray(self.look.pool_bgr, np.float32)
        rim = np.clip((1.0 - rho2) / 0.04, 0, 1)[..., None]  # soft 1-px-ish rim
        rad = np.where(inside[..., None], rad * (1 - rim) + pool * rim, rad)
        if self.texture:
            rad = rad * (1 - ox_alpha[..., None]) + ox_col * ox_alpha[..., None]
        # --- specular reflection of the arc in the liquid (view dependent)
        if self.glare:
            n = heightfield_normals(hfun, x, y, h=0.01)
            C = self.rig.T_world_left[:3, 3] if side == "left" else self.rig.T_world_right[:3, 3]
            L = np.array([xa, ya, 2.5], np.float32)
            v = C.astype(np.float32) - p
            v /= np.linalg.norm(v, axis=-1, keepdims=True)
            li = L - p
            li /= np.linalg.norm(li, axis=-1, keepdims=True)
            hv = v + li
            hv /= np.linalg.norm(hv, axis=-1, keepdims=True)
            nh = np.clip(np.einsum("...k,...k->...", n, hv), 0, 1)
            spec = self.look.specular * nh ** self.look.specular_exponent
            spec *= inside * (1.0 - (ox_alpha if self.texture else 0.0))
            rad = rad + spec[..., None] * np.array([0.85, 0.95, 1.0], np.float32)
        rad = np.where(valid[..., None], rad, 0.0).astype(np.float32)
        # --- arc column glare and the wire (3-D: distance of each ray to the arc axis)
        if self.glare:
            o = self.rig.T_world_left[:3, 3] if side == "left" else self.rig.T_world_right[:3, 3]
            hit_t = np.where(valid, np.linalg.norm(p - o.astype(np.float32), axis=-1), np.inf)
            rad = self._arc(rad, cam, T_cam_world, ss, xa, ya, hit_t)
        if self.spatter:
            rad = self._spatter(rad, cam, T_cam_world, ss, index)
        img = downsample(rad, ss)
        rng = np.random.default_rng([self.seed, index, 0 if side == "left" else 1]) if self.noise else None
        dist = float(np.linalg.norm(apply_T(T_cam_world, np.array([[0.0, 0, 0]]))))
        blur = self.rig.defocus_sigma_px(dist, side)
        return expose(img, rng=rng, blur_sigma_px=blur, read_noise_dn=1.5, full_well_e=12000)

    def _sample(self, tex: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        mx = ((x - self._x0) / self._tex_res).astype(np.float32)
        my = ((y - self._y0) / self._tex_res).astype(np.float32)
        return cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)

    def _particles(self, s: PoolShape, index: int, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Colour (H, W, 3) and coverage (H, W) of the oxide and tracer particles at the hit points."""
        if not self.texture:
            return np.zeros(x.shape + (3,), np.float32), np.zeros(x.shape, np.float32)
        cache = self.__dict__.setdefault("_particle_cache", {})
        if index not in cache:
            cache.clear()
            cache[index] = self._particle_raster(s, index)
        cov, col, x0, y0, res = cache[index]
        mx = ((x - x0) / res).astype(np.float32)
        my = ((y - y0) / res).astype(np.float32)
        a = cv2.remap(cov, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        c = cv2.remap(col, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        a = np.clip(a, 0, 1)
        c = np.where(a[..., None] > 1e-3, c / np.maximum(a[..., None], 1e-3), 0)
        # Particles exist only on the liquid.
        a = a * (_rho2(s, x, y) < 1.0)
        return c.astype(np.float32), a.astype(np.float32)

    def _particle_raster(self, s: PoolShape, index: int) -> tuple:
        """World-plane rasters (coverage, premultiplied colour) of the particles at ``index``."""
        t = index / self.nominal_fps
        px, py = _polar_to_xy(s, self._ox_rho, self._ox_phi + self._ox_omega * t)
        base = np.asarray(self.look.pool_bgr, np.float32)
        cols = np.where(self._ox_bright[:, None], np.array([0.55, 0.8, 0.95], np.float32)[None] * 0.9,
                        base[None] * self._ox_shade[:, None])
        radii = self._ox_r
        tr = self.tracers(index)
        if len(tr):
            px = np.concatenate([px, tr[:, 0]])
            py = np.concatenate([py, tr[:, 1]])
            cols = np.concatenate([cols, np.tile(np.array([[0.7, 0.72, 0.75]], np.float32), (len(tr), 1))])
            radii = np.concatenate([radii, np.full(len(tr), self.look.tracer_radius_mm)])
        # Rasterise the particles into world-plane rasters (anti-aliased), then sample.
        res = 0.02
        x0, y0 = s.x_c - s.a_rear - 1.0, s.y_c - s.b - 1.0
        nx = int((s.a_front + s.a_rear + 2.0) / res) + 1
        ny = int((2 * s.b + 2.0) / res) + 1
        shift = 4
        cov = np.zeros((ny, nx), np.float32)
        col = np.zeros((ny, nx, 3), np.float32)
        cu = np.rint((px - x0) / res * (1 << shift)).astype(int)
        cv_ = np.rint((py - y0) / res * (1 << shift)).astype(int)
        rr = np.maximum(np.rint(radii / res * (1 << shift)).astype(int), 1)
        order = np.argsort(radii)[::-1]
        for i in order:  # a few hundred discs; each drawn by OpenCV (no per-pixel Python loop)
            c = (float(cols[i, 0]), float(cols[i, 1]), float(cols[i, 2]))
            cv2.circle(col, (int(cu[i]), int(cv_[i])), int(rr[i]), c, -1, cv2.LINE_AA, shift)
            cv2.circle(cov, (int(cu[i]), int(cv_[i])), int(rr[i]), 1.0, -1, cv2.LINE_AA, shift)
        return cov, col, x0, y0, res

    def _rays_world(self, cam, T_cam_world: np.ndarray, ss: int) -> tuple[np.ndarray, np.ndarray]:
        d = cam.ray_map(ss)
        T_world_cam = np.linalg.inv(T_cam_world)
        R = T_world_cam[:3, :3].astype(np.float32)
        dw = d @ R.T
        dw /= np.linalg.norm(dw, axis=-1, keepdims=True)
        return T_world_cam[:3, 3].astype(np.float32), dw

    def _arc(self, rad: np.ndarray, cam, T_cam_world: np.ndarray, ss: int, xa: float, ya: float,
             hit_t: np.ndarray) -> np.ndarray:
        o, d = self._rays_world(cam, T_cam_world, ss)
        # Closest approach of each ray to the vertical arc axis (x = xa, y = ya).
        w = o[:2] - np.array([xa, ya], np.float32)
        dxy = d[..., :2]
        a = np.einsum("...k,...k->...", dxy, dxy)
        tt = -np.einsum("...k,k->...", dxy, w) / np.maximum(a, 1e-9)
        q = o + tt[..., None] * d
        dist = np.linalg.norm(q[..., :2] - np.array([xa, ya], np.float32), axis=-1)
        zq = q[..., 2]
        # Arc column from the pool surface to the wire tip (z = 4 mm), bell-shaped (wider at
        # the root), fading smoothly at both ends; hidden where the liquid surface is in front.
        along = np.clip(zq / 4.0, 0, 1)
        ends = 1.0 / (1.0 + np.exp(-(zq + 0.6) / 0.12)) / (1.0 + np.exp((zq - 4.0) / 0.2))
        visible = (tt < hit_t) | ~np.isfinite(hit_t)
        sig = self.look.arc_sigma_mm * (1.5 - 0.7 * along)
        core = self.look.arc_core * np.exp(-0.5 * (dist / sig) ** 2)
        halo = self.look.arc_halo * np.exp(-0.5 * (dist / (3.0 * sig)) ** 2) * (1.2 - along)
        glow = ((core + halo) * ends * visible)[..., None] * np.array([0.9, 0.95, 1.0], np.float32)
        # The wire above the arc (dark, occludes what is behind it).
        wire = (dist < 0.6) & (zq >= 4.0) & (zq < 30.0)
        out = np.where(wire[..., None], np.float32(0.03), rad + glow)
        return out.astype(np.float32)

    def _spatter(self, rad: np.ndarray, cam, T_cam_world: np.ndarray, ss: int, index: int) -> np.ndarray:
        pts, radii = self.spatter_points(index)
        if len(pts) == 0:
            return rad
        uv = cam.project(apply_T(T_cam_world, pts)) * ss + (ss - 1) / 2.0
        zc = apply_T(T_cam_world, pts)[:, 2]
        r_px = radii * cam.fx / zc * ss
        h, w = rad.shape[:2]
        out = rad.copy()
        for (u, v), r in zip(uv, r_px):  # a dozen droplets: small patches
            R = int(np.ceil(3 * r)) + 2
            u0, v0 = int(u) - R, int(v) - R
            if u0 >= w or v0 >= h or u0 + 2 * R < 0 or v0 + 2 * R < 0:
                continue
            yy, xx = np.mgrid[v0:v0 + 2 * R + 1, u0:u0 + 2 * R + 1]
            g = 3.0 * np.exp(-0.5 * ((xx - u) ** 2 + (yy - v) ** 2) / (0.6 * r) ** 2)
            ys, xs = slice(max(v0, 0), min(v0 + 2 * R + 1, h)), slice(max(u0, 0), min(u0 + 2 * R + 1, w))
            gs = g[ys.start - v0:ys.stop - v0, xs.start - u0:xs.stop - u0]
            out[ys, xs] += gs[..., None] * np.array([0.7, 0.9, 1.0], np.float32)
        return out


# ---------------------------------------------------------------------- helpers
def _rho2(s: PoolShape, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    xp = x - s.x_c
    a = np.where(xp >= 0, s.a_front, s.a_rear)
    return (xp / a) ** 2 + ((y - s.y_c) / s.b) ** 2


def _polar_to_xy(s: PoolShape, rho: np.ndarray, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = np.cos(phi)
    a = np.where(c >= 0, s.a_front, s.a_rear)
    return s.x_c + a * rho * c, s.y_c + s.b * rho * np.sin(phi)


def _bead(s: PoolShape, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Solidified bead crown behind the pool (mm): rises from the pool centre to the tail."""
    yr = np.clip(1.0 - ((y - s.y_c) / (s.b * 1.05)) ** 2, 0, 1)
    ramp = 1.0 / (1.0 + np.exp((x - (s.x_c - 0.55 * s.a_rear)) / (0.22 * s.a_rear)))
    return s.bead_mm * yr**1.5 * ramp


def _height(s: PoolShape, x: np.ndarray, y: np.ndarray, t: float) -> np.ndarray:
    rho2 = _rho2(s, x, y)
    inside = np.clip(1.0 - rho2, 0, None)
    bowl = -s.depth * inside**2
    osc = s.osc_amp_mm * np.cos(2 * np.pi * s.osc_hz * t) * inside**2 * np.cos(np.pi * np.sqrt(rho2) * 1.5)
    z = bowl + osc + _bead(s, x, y)
    if isinstance(x, np.ndarray) and x.dtype == np.float32:
        return z.astype(np.float32)
    return z


def _noise_texture(rng: np.random.Generator, shape: tuple[int, int], sigmas_texel: tuple[float, ...],
                   weights: tuple[float, ...]) -> np.ndarray:
    """Zero-mean, unit-std band-limited noise (sum of blurred white noise at several scales)."""
    acc = np.zeros(shape, np.float32)
    for sg, wt in zip(sigmas_texel, weights):
        n = rng.standard_normal(shape, dtype=np.float32)
        n = cv2.GaussianBlur(n, (0, 0), sg)
        n /= max(float(n.std()), 1e-9)
        acc += wt * n
    acc /= max(float(acc.std()), 1e-9)
    return acc


@register_scene("pool", "GMAW weld pool under the arc seen by the stereo rig (paper 002)")
def make_pool_scene(seed: int = 0, **options) -> WeldPoolScene:
    """GMAW weld pool under the arc seen by the stereo rig (paper 002)."""
    return WeldPoolScene(seed=seed, **options)


def ideal_preset_calibration(rig: StereoRig | None = None, first_mm: float = -10.0, step_mm: float = 0.5,
                             n_planes: int = 41):
    """A preset (dot-matrix) stereo calibration of ``rig`` built from the exact projections of
    the standard dot target at every stage plane (what a perfect dot detector would measure).

    For tests and benchmarks of the reconstruction that should not depend on the dot
    detector; the product path renders the planes (scene "dot-planes") and detects the dots
    (``core.calib.preset_stereo.calibrate_preset_stereo``).
    """
    from core.calib.dots import PlaneDots
    from core.calib.preset_stereo import PresetStereoCalibration
    from core.sim.dot_planes import DotPlanesScene

    rig = rig or default_rig()
    scene = DotPlanesScene(rig=rig, first_mm=first_mm, step_mm=step_mm, n_planes=n_planes, noise=False)
    left, right = [], []
    for p in range(n_planes):
        tr = scene.truth(p)
        for side, out in (("left", left), ("right", right)):
            d = np.asarray(tr[f"dots_{side}"], float).reshape(-1, 4)
            out.append(PlaneDots(d[:, :2].astype(int), d[:, 2:4]))
    return PresetStereoCalibration.from_planes(
        list(scene.planes_y_mm), left, right, scene.target.pitch_mm, rig.left.size,
        {"left": rig.left.camera_id, "right": rig.right.camera_id},
        {"source": "ideal projections of the dot target (simulation)", "rig": rig.name})
