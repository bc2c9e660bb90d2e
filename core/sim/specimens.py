"""Simulated surfaces for roughness and repair, with their ground truth kept.

- Roughness comparison specimens of four grades after paper 000's Ra 6.3 / 25 / 100 / 800 set
  (``comparison_specimen``): an isotropic Gaussian random roughness whose lateral correlation
  length grows with the grade (coarser specimens have larger grains), scaled so that the Sa of
  its 0.8 mm Gaussian roughness component equals the nominal Ra, on a gently curved form
  ("the surface of the comparison specimens itself is concave and convex"), plus scanner noise.
- Weld beads with roughness (``bead_map``): a bead cross-section on a plate, solidification
  ripples along the travel, and a roughness grade that may change along the weld.
- Flatbed lap welds with stripe loss (``lap_weld_scan``, paper 001 Fig. 1-3): per profile the
  true cross-section (upper plate, bead from A over C to the toe B, lower plate), the stripe
  intensity from the sensor geometry (laser sheet from above, camera 45 deg out of the sheet),
  a Lambertian + specular reflectance, and the loss: patches of ambient light where the stripe
  contrast is too low (intensity still measured, but noisier), specular glints that saturate
  (intensity unusable), and short speckle drop-outs.
- The noisy parabolic surface of paper 000 Fig. 9 / Table 2 (``noisy_paraboloid``).

Ground truth: ``truth`` dataclasses hold the exact surface, its exact roughness component
(high-pass by the ISO Gaussian transfer function applied in the Fourier domain, periodic, an
implementation independent of ``core.surface.datum``) and the loss causes. Units: mm.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from core.surface.heightmap import HeightMap

ALPHA = math.sqrt(math.log(2.0) / math.pi)


# ----------------------------------------------------------------------------- random fields
def _freq_grid(shape: tuple[int, int], dx: float, dy: float) -> tuple[np.ndarray, np.ndarray]:
    fy = np.fft.fftfreq(shape[0], dy)[:, None]
    fx = np.fft.rfftfreq(shape[1], dx)[None, :]
    return fx, fy


def iso_highpass_fft(z: np.ndarray, dx: float, dy: float, cutoff_mm: float) -> np.ndarray:
    """Roughness component of a periodic field: (1 - exp(-pi (alpha lambda_c f)^2)) in the Fourier domain."""
    fx, fy = _freq_grid(z.shape, dx, dy)
    g = np.exp(-math.pi * (ALPHA * cutoff_mm) ** 2 * (fx**2 + fy**2))
    return np.fft.irfft2(np.fft.rfft2(z) * (1.0 - g), s=z.shape)


def gaussian_random_field(shape: tuple[int, int], dx: float, dy: float, corr_mm: float,
                          rng: np.random.Generator) -> np.ndarray:
    """Periodic, zero-mean, unit-variance field with Gaussian autocorrelation exp(-r^2 / corr^2)."""
    fx, fy = _freq_grid(shape, dx, dy)
    amp = np.exp(-0.5 * (math.pi * corr_mm) ** 2 * (fx**2 + fy**2))
    w = np.fft.rfft2(rng.standard_normal(shape))
    f = np.fft.irfft2(w * amp, s=shape)
    f -= f.mean()
    s = f.std()
    return f / s if s > 0 else f


# ----------------------------------------------------------------------------- specimens
@dataclass(frozen=True)
class Grade:
    name: str          #: e.g. "Ra25"
    ra_um: float       #: nominal Sa of the 0.8 mm roughness component, um
    corr_mm: float     #: lateral correlation length of the roughness, mm
    label: str         #: weld grade this specimen stands for: smooth / rough / very rough


#: After paper 000's specimens (Fig. 11). The correlation lengths are the simulator's choice.
COMPARISON_GRADES: tuple[Grade, ...] = (
    Grade("Ra6.3", 6.3, 0.04, "smooth"),
    Grade("Ra25", 25.0, 0.08, "smooth"),
    Grade("Ra100", 100.0, 0.16, "rough"),
    Grade("Ra800", 800.0, 0.32, "very rough"),
)
GRADES_BY_NAME = {g.name: g for g in COMPARISON_GRADES}
#: Weld grades of paper 000 Fig. 15-16 (the simulator's choice). Their lateral scales are those of
#: the specimens that stand for each grade in the default grading (Ra6.3 / Ra100 / Ra800); their
#: heights are kept weld-like (a bead is ~1-2 mm high), so Sa alone does not tell "very rough".
WELD_GRADES: dict[str, Grade] = {
    "smooth": Grade("smooth", 8.0, 0.04, "smooth"),
    "rough": Grade("rough", 40.0, 0.16, "rough"),
    "very rough": Grade("very rough", 90.0, 0.32, "very rough"),
}


def grade(name: str) -> Grade:
    if name in GRADES_BY_NAME:
        return GRADES_BY_NAME[name]
    if name in WELD_GRADES:
        return WELD_GRADES[name]
    raise ValueError(f"unknown grade {name!r}; known: {', '.join(list(GRADES_BY_NAME) + list(WELD_GRADES))}")


@dataclass
class SurfaceTruth:
    z_mm: np.ndarray            #: exact surface (no scanner noise)
    roughness_mm: np.ndarray    #: exact 0.8 mm (cutoff) roughness component of the surface (periodic FFT)
    form_mm: np.ndarray         #: smooth form part (z - random roughness)
    grade_map: np.ndarray | None = None   #: per-row grade index (beads)
    grades: tuple[str, ...] = ()
    meta: dict = field(default_factory=dict)


@dataclass
class SimSurface:
    heightmap: HeightMap        #: what the scanner delivers (truth + noise)
    truth: SurfaceTruth


def scaled_roughness(shape: tuple[int, int], dx: float, dy: float, ra_um: float, corr_mm: float,
                     cutoff_mm: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(field, its exact roughness component), scaled so the roughness component has Sa = ra_um (mm out)."""
    f = gaussian_random_field(shape, dx, dy, corr_mm, rng)
    r = iso_highpass_fft(f, dx, dy, cutoff_mm)
    sa = float(np.abs(r - r.mean()).mean())
    s = (ra_um * 1e-3) / sa if sa > 0 else 0.0
    return f * s, r * s


def comparison_specimen(
    grade_name: str = "Ra25",
    size_mm: tuple[float, float] = (10.0, 40.0),
    spacing_mm: float = 0.02,
    noise_um: float = 1.0,
    cutoff_mm: float = 0.8,
    form_um: float = 30.0,
    seed: int = 0,
) -> SimSurface:
    """A roughness comparison specimen scanned as (width x, length y) = ``size_mm``.

    ``noise_um``: scanner height noise (sigma, white). ``form_um``: amplitude of the long-wave form.
    """
    g = grade(grade_name)
    rng = np.random.default_rng(seed)
    nx, ny = int(round(size_mm[0] / spacing_mm)), int(round(size_mm[1] / spacing_mm))
    rough, rough_r = scaled_roughness((ny, nx), spacing_mm, spacing_mm, g.ra_um, g.corr_mm, cutoff_mm, rng)
    x = np.arange(nx) * spacing_mm
    y = np.arange(ny) * spacing_mm
    X, Y = np.meshgrid(x, y)
    phase = rng.uniform(0, 2 * math.pi, 2)
    form = form_um * 1e-3 * (np.sin(2 * math.pi * X / 23.0 + phase[0]) * np.cos(2 * math.pi * Y / 31.0 + phase[1]))
    form_r = iso_highpass_fft(form, spacing_mm, spacing_mm, cutoff_mm)
    z = form + rough
    meas = z + rng.standard_normal(z.shape) * noise_um * 1e-3
    hm = HeightMap(meas, spacing_mm, spacing_mm, meta={"specimen": g.name, "ra_um": g.ra_um, "corr_mm": g.corr_mm,
                                                        "label": g.label, "noise_um": noise_um})
    truth = SurfaceTruth(z_mm=z, roughness_mm=rough_r + form_r, form_mm=form, grades=(g.name,),
                         meta={"seed": seed, "cutoff_mm": cutoff_mm})
    return SimSurface(hm, truth)


# ----------------------------------------------------------------------------- weld beads
def bead_profile(x: np.ndarray, width_mm: float, height_mm: float, toe_mm: float = 0.4) -> np.ndarray:
    """Cross-section of a butt/bead-on-plate weld: a circular cap blended into the plate at the toes."""
    half = width_mm / 2
    r = (half**2 + height_mm**2) / (2 * height_mm)
    cap = np.sqrt(np.maximum(r**2 - x**2, 0.0)) - (r - height_mm)
    # smooth maximum of cap and plate (0) over ``toe_mm`` gives the little extension at the toe
    k = toe_mm / 4
    return k * np.logaddexp(cap / k, 0.0)


def bead_map(
    length_mm: float = 60.0,
    width_mm: float = 14.0,
    spacing_mm: float = 0.05,
    bead_width_mm: float = 8.0,
    bead_height_mm: float = 2.0,
    grades: tuple[tuple[float, str], ...] = ((0.0, "smooth"), (20.0, "rough"), (40.0, "very rough")),
    ripple_mm: float = 0.03,
    ripple_pitch_mm: float = 1.2,
    noise_um: float = 1.0,
    cutoff_mm: float = 0.8,
    seed: int = 0,
) -> SimSurface:
    """A weld bead along y on a plate (x across), with roughness grades changing along the weld.

    ``grades``: (y_start_mm, grade name) in increasing y; each stretch gets that grade's roughness.
    The roughness stretches are cross-faded over 1 mm. Ripples: chevron-shaped solidification
    ripples of amplitude ``ripple_mm`` and pitch ``ripple_pitch_mm``.
    """
    rng = np.random.default_rng(seed)
    nx, ny = int(round(width_mm / spacing_mm)), int(round(length_mm / spacing_mm))
    x = (np.arange(nx) - (nx - 1) / 2) * spacing_mm
    y = np.arange(ny) * spacing_mm
    X, Y = np.meshgrid(x, y)
    wobble = 0.2 * np.sin(2 * math.pi * y / 37.0 + rng.uniform(0, 6.3))[:, None]
    form = bead_profile(X - wobble, bead_width_mm, bead_height_mm)
    on_bead = np.clip(form / bead_height_mm * 3, 0, 1)
    ripple = ripple_mm * on_bead * np.sin(2 * math.pi * (Y - 0.08 * X**2) / ripple_pitch_mm)
    starts = np.array([s for s, _ in grades], float)
    names = tuple(n for _, n in grades)
    idx = np.clip(np.searchsorted(starts, y, side="right") - 1, 0, len(names) - 1)
    rough = np.zeros((ny, nx))
    rough_r = np.zeros((ny, nx))
    weights = np.zeros((len(names), ny))
    for gi, name in enumerate(names):
        g = grade(name)
        f, fr = scaled_roughness((ny, nx), spacing_mm, spacing_mm, g.ra_um, g.corr_mm, cutoff_mm, rng)
        lo = starts[gi]
        hi = starts[gi + 1] if gi + 1 < len(names) else np.inf
        w = np.clip((y - lo) / 1.0 + 0.5, 0, 1) * np.clip((hi - y) / 1.0 + 0.5, 0, 1)
        if gi == 0:
            w = np.clip((hi - y) / 1.0 + 0.5, 0, 1)
        if gi == len(names) - 1:
            w = np.clip((y - lo) / 1.0 + 0.5, 0, 1) if gi > 0 else np.ones_like(y)
        weights[gi] = w
        rough += f * w[:, None]
        rough_r += fr * w[:, None]
    z = form + ripple + rough
    meas = z + rng.standard_normal(z.shape) * noise_um * 1e-3
    hm = HeightMap(meas, spacing_mm, spacing_mm, float(x[0]), 0.0,
                   meta={"bead_width_mm": bead_width_mm, "bead_height_mm": bead_height_mm, "grades": list(grades)})
    truth = SurfaceTruth(z_mm=z, roughness_mm=rough_r, form_mm=form + ripple, grade_map=idx.astype(np.int16),
                         grades=names, meta={"seed": seed, "weights": weights})
    return SimSurface(hm, truth)


# ----------------------------------------------------------------------------- paraboloid
def noisy_paraboloid(
    size_mm: float = 10.0,
    spacing_mm: float = 0.02,
    top: float = 100.0,
    drop: float = 8.5,
    noise: float = 0.05,
    seed: int = 0,
) -> tuple[HeightMap, np.ndarray]:
    """Paper 000 Fig. 9: an ideal paraboloid z = top - drop * (r / r_max)^2 (values 91.5..100 as in
    Table 2) plus white noise of sigma ``noise`` (same unit). Returns (noisy map, ideal surface)."""
    rng = np.random.default_rng(seed)
    n = int(round(size_mm / spacing_mm))
    c = (np.arange(n) - (n - 1) / 2) * spacing_mm
    X, Y = np.meshgrid(c, c)
    rmax2 = 2 * (size_mm / 2) ** 2
    ideal = top - drop * (X**2 + Y**2) / rmax2
    return HeightMap(ideal + rng.standard_normal(ideal.shape) * noise, spacing_mm, spacing_mm,
                     float(c[0]), float(c[0])), ideal


# ----------------------------------------------------------------------------- lap welds + stripe loss
LOSS_NONE, LOSS_AMBIENT, LOSS_SPECULAR, LOSS_SPECKLE = 0, 1, 2, 3


@dataclass(frozen=True)
class SensorGeometry:
    """Where the laser and the camera are, in the weld cross-section frame (x across, z up, y travel), mm.

    The laser sheet is the plane y = 0, fanned from (laser_x_mm, 0, laser_z_mm). The camera sits
    out of the sheet, 45 deg from it (paper 001: "the angle between the laser plane and the
    receiver plane is 45 deg"), at (cam_x_mm, cam_y_mm, cam_z_mm). This is the cube S_l, S_w, H of
    paper 001 Fig. 3: H = laser height, S_l = cam x offset, S_w = cam y offset.
    """

    laser_x_mm: float = 0.0
    laser_z_mm: float = 150.0
    cam_x_mm: float = 0.0
    cam_y_mm: float = 106.0
    cam_z_mm: float = 106.0


@dataclass
class LapWeldTruth:
    z_mm: np.ndarray          #: (P, N) true heights of every stripe point
    cause: np.ndarray         #: (P, N) int8 LOSS_* code of each point
    a_x_mm: np.ndarray        #: (P,) x of the end point A, on the upper plate
    b_x_mm: np.ndarray        #: (P,) x of the toe B, on the lower plate
    c_x_mm: np.ndarray        #: (P,) x of the top C
    defects: list = field(default_factory=list)
    grade_rows: np.ndarray | None = None   #: (P,) index into ``grades`` of each profile
    grades: tuple[str, ...] = ()


@dataclass
class LapWeldScan:
    """Profiles of a flatbed lap weld as the stripe extractor reports them.

    ``z_mm`` is NaN where the stripe was lost; ``intensity`` (stripe intensity per unit length,
    relative) is still measured there except at saturated points, which carry ``saturated``
    True (their intensity is clipped and unusable).
    """

    x_mm: np.ndarray          #: (N,) stripe sample positions across the weld
    y_mm: np.ndarray          #: (P,) profile positions along the weld
    z_mm: np.ndarray          #: (P, N)
    intensity: np.ndarray     #: (P, N)
    saturated: np.ndarray     #: (P, N) bool
    geometry: SensorGeometry
    truth: LapWeldTruth

    @property
    def lost(self) -> np.ndarray:
        return ~np.isfinite(self.z_mm)


def _arc_through(xa: float, za: float, xb: float, zb: float, zc: float) -> tuple[float, float, float]:
    """Circle (xc, z0, R) through A and B whose apex (xc, z0 + R) is at height zc."""
    # Unknowns xc, R with z0 = zc - R:  (x - xc)^2 + (z - zc + R)^2 = R^2 for A and B.
    # => (x - xc)^2 + (z - zc)^2 + 2 R (z - zc) = 0  -> R = -((x - xc)^2 + (z - zc)^2) / (2 (z - zc))
    def r_of(xc: float, x: float, z: float) -> float:
        return -((x - xc) ** 2 + (z - zc) ** 2) / (2 * (z - zc))

    lo, hi = xa, xb
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if r_of(mid, xa, za) > r_of(mid, xb, zb):
            hi = mid
        else:
            lo = mid
    xc = 0.5 * (lo + hi)
    r = r_of(xc, xa, za)
    return xc, zc - r, r


def lap_weld_section(x: np.ndarray, plate_mm: float, xa: float, xb: float, zc: float,
                     toe_mm: float = 0.5) -> tuple[np.ndarray, tuple[float, float, float]]:
    """True lap-weld cross-section: upper plate (z = plate) for x < A, an arc A-C-B, lower plate z = 0 past B.

    The arc meets the lower plate in a smooth extension of width ``toe_mm`` at the toe (paper 001:
    "a small part of extension is formed around the weld toe"). Returns (z, (xc, z0, R)).
    """
    xc, z0, r = _arc_through(xa, plate_mm, xb, 0.0, zc)
    inside = r**2 - (x - xc) ** 2
    arc = np.where(inside > 0, z0 + np.sqrt(np.clip(inside, 0.0, None)), -50.0)
    k = toe_mm / 4
    z = np.where(x <= xa, plate_mm, k * np.logaddexp(arc / k, 0.0))
    return z, (xc, z0, r)


def reflected_intensity(x: np.ndarray, z: np.ndarray, dzdx: np.ndarray, dzdy: np.ndarray, geo: SensorGeometry,
                        albedo: float = 1.0, specular: float = 1.2, shininess: float = 40.0) -> tuple[np.ndarray, np.ndarray]:
    """(diffuse, specular) stripe intensity of points on the sheet y = 0 (relative units).

    Diffuse: albedo * cos(theta_i) / r_laser (a fan sheet's irradiance falls as 1 / r).
    Specular: Blinn-Phong lobe (n . h)^shininess between the laser and camera directions.
    """
    n = np.stack([-dzdx, -dzdy, np.ones_like(z)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    to_l = np.stack([geo.laser_x_mm - x, np.zeros_like(x), geo.laser_z_mm - z], -1)
    rl = np.linalg.norm(to_l, axis=-1)
    wl = to_l / rl[..., None]
    to_c = np.stack([geo.cam_x_mm - x, np.full_like(x, geo.cam_y_mm), geo.cam_z_mm - z], -1)
    wc = to_c / np.linalg.norm(to_c, axis=-1, keepdims=True)
    h = wl + wc
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    cos_i = np.clip((n * wl).sum(-1), 0, None)
    nh = np.clip((n * h).sum(-1), 0, None)
    scale = geo.laser_z_mm  # so that a flat point under the laser has diffuse ~ albedo
    diffuse = albedo * cos_i * scale / rl
    spec = specular * nh**shininess * scale / rl
    return diffuse, spec


SATURATION_LEVEL = 1.6


def stripe_loss(
    x: np.ndarray, y: np.ndarray, z: np.ndarray, dzdy: np.ndarray | None, geometry: SensorGeometry,
    loss_target: float = 0.3, intensity_noise: float = 0.03, speckle_share: float = 0.12,
    height_noise_mm: float = 0.005, rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stripe intensity and loss on profiles z (P, N) at x (N,), y (P,) (paper 001 Fig. 1).

    Returns (z measured with NaN where lost, intensity, saturated mask, cause codes LOSS_*).
    Specular glints (intensity above ``SATURATION_LEVEL``) saturate: lost, intensity clipped.
    Ambient-light patches (smooth blobs 0.5-1.5 mm x 0.5-2 mm) make the stripe too faint against
    the background where intensity / ambient falls below a limit, set so that
    ``loss_target * (1 - speckle_share)`` of the points are lost; their intensity is still
    measured but noisier. Short speckle drop-outs (1-3 points) make the rest.
    """
    rng = rng or np.random.default_rng(0)
    P, n = z.shape
    dx = float(np.median(np.diff(x)))
    dzdx = np.gradient(z, dx, axis=1)
    X = np.broadcast_to(x, z.shape)
    diffuse, spec = reflected_intensity(X, z, dzdx, np.zeros_like(z) if dzdy is None else dzdy, geometry)
    true_int = diffuse + spec
    measured = true_int * (1 + intensity_noise * rng.standard_normal(z.shape))
    cause = np.zeros(z.shape, np.int8)
    saturated = true_int > SATURATION_LEVEL
    cause[saturated] = LOSS_SPECULAR
    amb = np.zeros(z.shape)
    length = P * (float(np.median(np.diff(y))) if P > 1 else 1.0)
    n_blobs = max(1, int(round(1.5 * length * (x[-1] - x[0]) / 20.0)))
    for _ in range(n_blobs):
        bx, by = rng.uniform(x[0], x[-1]), rng.uniform(y[0] - 1, y[-1] + 1)
        sx, sy = rng.uniform(0.5, 1.5), rng.uniform(0.5, 2.0)
        amb += rng.uniform(0.6, 1.4) * np.exp(-0.5 * (((x[None, :] - bx) / sx) ** 2 + ((y[:, None] - by) / sy) ** 2))
    ratio = amb / np.maximum(true_int, 1e-6)
    amb_target = loss_target * (1.0 - speckle_share)
    thr = np.quantile(ratio[~saturated], 1.0 - amb_target) if amb_target > 0 else np.inf
    ambient_lost = (ratio > thr) & ~saturated
    cause[ambient_lost] = LOSS_AMBIENT
    noise = 0.03 * np.sqrt(amb / max(thr, 1e-9)) * rng.standard_normal(z.shape)
    measured = np.where(ambient_lost, measured + noise, measured)
    n_speckle = int(round(speckle_share * loss_target * z.size / 2.0))
    if n_speckle:
        pp = rng.integers(0, P, n_speckle)
        ii = rng.integers(0, max(n - 3, 1), n_speckle)
        ll = rng.integers(1, 4, n_speckle)
        hit = np.zeros(z.shape, bool)
        for k in range(3):
            sel = ll > k
            hit[pp[sel], np.minimum(ii[sel] + k, n - 1)] = True
        cause[hit & (cause == LOSS_NONE)] = LOSS_SPECKLE
    lost = cause != LOSS_NONE
    z_meas = np.where(lost, np.nan, z + height_noise_mm * rng.standard_normal(z.shape))
    intensity = np.where(saturated, SATURATION_LEVEL, measured)
    return z_meas, intensity, saturated, cause


def lap_weld_scan(
    n_profiles: int = 200,
    spacing_mm: float = 0.05,
    profile_pitch_mm: float = 0.1,
    half_width_mm: float = 10.0,
    plate_mm: float = 3.0,
    loss_target: float = 0.3,
    intensity_noise: float = 0.03,
    defect_rate: float = 0.3,
    speckle_share: float = 0.12,
    grades: tuple[tuple[float, str], ...] | None = None,
    ripple_mm: float = 0.04,
    geometry: SensorGeometry | None = None,
    seed: int = 0,
) -> LapWeldScan:
    """Profiles of a flatbed lap weld with stripe loss (paper 001 Fig. 1), truth kept.

    Args:
        n_profiles: profiles along the weld, ``profile_pitch_mm`` apart.
        spacing_mm: stripe sample spacing across the weld; x runs -half_width..+half_width.
        plate_mm: upper plate thickness (the upper plate is on the left, x < A).
        loss_target: wanted mean share of lost stripe points (ambient patches are scaled to
            ``1 - speckle_share`` of it, short speckle drop-outs make the rest; saturated glints,
            if any, add on top).
        speckle_share: share of the loss from short (1-3 point) drop-outs.
        grades: optional (y_start_mm, grade) stretches of bead roughness (``WELD_GRADES`` or
            specimen names); None gives a fine 10 um roughness only.
        ripple_mm: amplitude of the solidification ripples (their slopes along y make the glints).
        intensity_noise: relative (speckle) noise of the measured intensity.
        defect_rate: share of the weld length carrying a local defect (bump or undercut).
    """
    geo = geometry or SensorGeometry()
    rng = np.random.default_rng(seed)
    x = np.arange(-half_width_mm, half_width_mm + 1e-9, spacing_mm)
    n = x.size
    y = np.arange(n_profiles) * profile_pitch_mm
    # Slowly varying bead geometry along the weld
    def slow(amp: float, period: float) -> np.ndarray:
        return amp * np.sin(2 * math.pi * y / period + rng.uniform(0, 2 * math.pi))

    xa = -2.5 + slow(0.25, 17.0)
    xb = 3.5 + slow(0.3, 23.0)
    zc = plate_mm + 1.0 + slow(0.15, 13.0)
    z = np.empty((n_profiles, n))
    for p in range(n_profiles):
        z[p], _ = lap_weld_section(x, plate_mm, xa[p], xb[p], zc[p])
    # Ripples along the travel (they tilt the normal in y and make glints)
    on_bead = (x[None, :] > xa[:, None]) & (x[None, :] < xb[:, None])
    ripple_pitch = 1.1
    ripple_amp = ripple_mm
    phase = 2 * math.pi * (y[:, None] - 0.05 * (x[None, :] - 0.5) ** 2) / ripple_pitch
    z += ripple_amp * np.sin(phase) * on_bead
    dzdy = ripple_amp * 2 * math.pi / ripple_pitch * np.cos(phase) * on_bead
    # Defects: local bumps (spatter, droplet deposition) and undercut-like dips on the bead
    defects = []
    n_def = int(round(defect_rate * n_profiles * profile_pitch_mm / 2.0))
    for _ in range(n_def):
        yc = rng.uniform(y[0], y[-1] + profile_pitch_mm)
        xc = rng.uniform(-1.5, 2.5)
        amp = rng.choice([-1, 1]) * rng.uniform(0.25, 0.5)
        sx, sy = rng.uniform(0.4, 0.9), rng.uniform(0.5, 1.2)
        bump = amp * np.exp(-0.5 * (((x[None, :] - xc) / sx) ** 2 + ((y[:, None] - yc) / sy) ** 2))
        z += bump * on_bead
        defects.append({"x_mm": xc, "y_mm": yc, "height_mm": amp, "sx_mm": sx, "sy_mm": sy})
    # roughness of the bead surface
    bead_w = np.clip(np.minimum(x[None, :] - xa[:, None], xb[:, None] - x[None, :]) / 0.5, 0, 1)
    if grades is None:
        z += 0.01 * gaussian_random_field(z.shape, spacing_mm, profile_pitch_mm, 0.1, rng) * bead_w
        grade_rows = np.zeros(n_profiles, np.int16)
    else:
        starts = np.array([g0 for g0, _ in grades], float)
        grade_rows = np.clip(np.searchsorted(starts, y, side="right") - 1, 0, len(grades) - 1).astype(np.int16)
        for gi, (_, name) in enumerate(grades):
            g = grade(name)
            f, _ = scaled_roughness(z.shape, spacing_mm, profile_pitch_mm, g.ra_um, g.corr_mm, 0.8, rng)
            lo = starts[gi]
            hi = starts[gi + 1] if gi + 1 < len(grades) else np.inf
            w = np.clip((y - lo) / 1.0 + 0.5, 0, 1) if gi > 0 else np.ones_like(y)
            w = w * (np.clip((hi - y) / 1.0 + 0.5, 0, 1) if np.isfinite(hi) else 1.0)
            z += f * w[:, None] * bead_w
    z_meas, intensity, saturated, cause = stripe_loss(x, y, z, dzdy, geo, loss_target, intensity_noise,
                                                      speckle_share, rng=rng)
    truth = LapWeldTruth(z_mm=z, cause=cause, a_x_mm=xa, b_x_mm=xb, c_x_mm=np.full(n_profiles, np.nan), defects=defects,
                         grade_rows=grade_rows, grades=tuple(n for _, n in grades) if grades else ())
    # C: the top of each true profile
    truth.c_x_mm = x[np.argmax(z, axis=1)]
    return LapWeldScan(x_mm=x, y_mm=y, z_mm=z_meas, intensity=intensity, saturated=saturated, geometry=geo, truth=truth)


def bead_scan(
    length_mm: float = 60.0,
    spacing_mm: float = 0.05,
    grades: tuple[tuple[float, str], ...] = ((0.0, "smooth"), (20.0, "rough"), (40.0, "very rough")),
    loss_target: float = 0.15,
    ripple_mm: float = 0.005,
    geometry: SensorGeometry | None = None,
    seed: int = 0,
) -> LapWeldScan:
    """A weld bead on a plate (``bead_map``) scanned profile by profile, with stripe loss (``stripe_loss``).

    The rows of the result are the profiles (y along the weld, ``spacing_mm`` apart); the truth
    keeps the exact surface and each row's grade.
    """
    geo = geometry or SensorGeometry()
    sim = bead_map(length_mm=length_mm, width_mm=20.0, spacing_mm=spacing_mm, grades=grades, ripple_mm=ripple_mm,
                   noise_um=0.0, seed=seed)
    hm = sim.heightmap
    z = sim.truth.z_mm
    x, y = hm.x_mm, hm.y_mm
    dzdy = np.gradient(z, spacing_mm, axis=0)
    rng = np.random.default_rng((seed, 1))
    z_meas, intensity, saturated, cause = stripe_loss(x, y, z, dzdy, geo, loss_target, rng=rng)
    bw = sim.heightmap.meta["bead_width_mm"] / 2
    truth = LapWeldTruth(z_mm=z, cause=cause, a_x_mm=np.full(y.size, -bw), b_x_mm=np.full(y.size, bw),
                         c_x_mm=x[np.argmax(z, axis=1)], grade_rows=sim.truth.grade_map, grades=sim.truth.grades)
    return LapWeldScan(x_mm=x, y_mm=y, z_mm=z_meas, intensity=intensity, saturated=saturated, geometry=geo, truth=truth)
