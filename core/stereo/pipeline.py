"""The whole weld-pool reconstruction of one synchronised pair -> ``PoolResult``.

Stages (paper 002 sections 4-7; each timed in ``PoolResult.stage_seconds``):

1. ``preprocess`` (section 4) of both images; the right image is first **pre-warped** into the
   left image's frame by the homography of the plate-level reference plane z = ``z_ref_mm``
   given by the calibration (``core.stereo.triangulate.reference_homography``). The rig's
   cameras converge by ~29 deg, so without it the pool surface is sheared by ~0.6 between the
   views and descriptors do not match; after it, a point's two images differ only by its
   height parallax (``parallax_px_per_mm`` px per mm, along the epipolar direction).
2. ``detect``: SURF fast-Hessian + KAZE + BRISK in the pool ROI, outside glare (section 5.1-5.3).
3. ``describe``: 64-d SURF + 6-d colour = 70-d (Eq. 14-18).
4. ``match``: Euclidean nearest neighbour with the 0.6 ratio test (Eq. 19).
5. ``ransac``: the pre-processing model (Eq. 20-23) on the pre-warped displacements, then the
   pre-tested RANSAC (Eq. 24-26) and verification on the raw pixel pairs.
   ``guided`` (Weldscope's addition, ``core.stereo.guided``): the inliers seed a parallax field;
   corners of the left image are tracked into the pre-warped right image (band-passed pyramidal
   LK, forward-backward checked) and epipolar-checked against the RANSAC model: ~5x the points,
   each sub-pixel.
6. ``triangulate``: inlier pairs through the calibration (the preset lookup of section 3, or the
   true rig model in tests); pairs outside the calibrated volume, with a consistency residual
   above ``max_residual_mm`` or outside ``height_range_mm`` are dropped.
7. ``surface``: LOWESS, pool centre, symmetric completion, mesh, depth / width / length (7.1).

Left and right images are processed in two threads (OpenCV and numpy release the GIL).
Errors a technician can act on are raised as ``core.errors`` exceptions: images of different
sizes (InputError), a calibration for another image size or another rig (CompatibilityError),
a pair without texture or without enough consistent matches (``NoSurfaceError``, an
InputError: no surface is invented), the same picture twice or left and right swapped
(``PairOrderError``, a NoSurfaceError). Doubts that do not stop the reconstruction are
warnings in ``PoolResult.messages`` (``summary()["warnings"]``): the calibration's target record
or geometry (``core.stereo.plausibility``), the plate level, a pool outside ``PoolConfig.limits``.
"""
from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import cv2
import numpy as np

from core.errors import CompatibilityError, InputError
from core.progress import Progress, report
from core.stereo.descriptor import colour6, surf64
from core.stereo.detectors import DetectorConfig, Keypoints, detect, make_cv_detectors
from core.stereo.guided import GuidedConfig, guided_pairs
from core.stereo.matching import Matches, match_ratio
from core.stereo.plausibility import PoolLimits, calibration_warnings, pool_warnings
from core.stereo.preprocess import Preprocessed, preprocess, to_bgr8
from core.stereo.ransac import (
    MODELS, RansacResult, improved_ransac, model_errors, opencv_ransac, pretested_ransac,
)
from core.stereo.surface import PoolSurface, SurfaceConfig, reconstruct_surface
from core.stereo.triangulate import Triangulator, parallax_px_per_mm, reference_homography, triangulator_for


class NoSurfaceError(InputError):
    """The pair does not support a reconstruction (no texture, too few consistent matches)."""


class PairOrderError(NoSurfaceError):
    """The two images are the same picture, or left and right look swapped."""


@dataclass
class PoolConfig:
    """Settings of the reconstruction (defaults: the paper's values where it gives them)."""

    detectors: DetectorConfig = field(default_factory=DetectorConfig)
    colour_mode: str = "std"            #: "std" or "paper" (Eq. 16 as printed), see descriptor.py
    colour_weight: float = 2.0
    descriptor_scale: float | None = None  #: None: each keypoint's own scale; else fixed sigma px
    ratio: float = 0.6                  #: ratio test (paper 0.6)
    prewarp: bool = True
    z_ref_mm: float = -0.5              #: reference plane of the pre-warp (mid pool height)
    dk: float = 0.9                     #: pre-processing slope tolerance (paper 0.9)
    dd_px: float | None = None          #: length tolerance px (paper 13); None: from height_window_mm
    height_window_mm: float = 1.6       #: heights kept around the median by the length criterion
    top_fraction: float = 0.8           #: paper: median of the shortest 80 %
    min_len_px: float = 3.0             #: shorter displacements pass the slope test
    preprocess_model: bool = True       #: the pre-processing model of Eq. 20-23
    model: str = "fundamental"          #: "fundamental" | "affine" | "homography" (paper)
    ransac: str = "improved"            #: "improved" | "traditional" | "opencv:<METHOD>"
    threshold_px: float = 1.0           #: verification threshold
    t_p_px: float = 0.6                 #: pre-test threshold (paper 0.6)
    n_sample: int | None = None         #: pre-test n (default m + 2)
    max_iterations: int = 1500          #: paper k' = 1500
    confidence: float = 0.99
    guided: bool = True                 #: guided refinement + densification (core.stereo.guided)
    keep_unrefined: bool = True         #: keep inliers the guided stage could not refine
    glare_dilate_px: int = 8            #: growth of the glare mask (features near glare are biased)
    arc_margin_px: int = 20             #: points this close to glare do not count for width / length
    guided_config: GuidedConfig = field(default_factory=GuidedConfig)
    max_residual_mm: float = 0.06       #: triangulation consistency gate
    height_range_mm: tuple[float, float] = (-4.0, 2.0)
    min_keypoints: int = 30
    min_matches: int = 12
    min_points: int = 12
    min_consistent_fraction: float = 0.5
    surface: SurfaceConfig = field(default_factory=SurfaceConfig)
    limits: PoolLimits = field(default_factory=PoolLimits)   #: plausible GMAW pool (warnings outside)
    check_calibration: bool = True      #: target-record and square-pixel checks of a preset calibration
    check_order: bool = True            #: on too few matches, tell a swapped or duplicated pair
    threads: bool = True
    seed: int = 0


@dataclass
class PoolResult:
    """Everything the reconstruction of one pair produced (pixels: raw image px of each camera;
    world: the calibration's frame, mm)."""

    matches: int
    inliers: int
    inlier_rate: float
    points: int
    depth_mm: float
    width_mm: float
    length_mm: float
    seconds: float
    stage_seconds: dict
    uv_left: np.ndarray            #: (M, 2) putative matches, left px
    uv_right: np.ndarray           #: (M, 2) putative matches, right px (raw, not pre-warped)
    inlier_mask: np.ndarray        #: (M,) RANSAC inliers
    point_uv_left: np.ndarray      #: (K, 2) left px of the points of the cloud
    point_uv_right: np.ndarray     #: (K, 2) right px (raw) of the points of the cloud
    point_source: np.ndarray       #: (K,) 0 refined inlier, 1 inlier as matched, 2 guided pair
    xyz_mm: np.ndarray             #: (K, 3) the triangulated points (world mm)
    residual_mm: np.ndarray        #: (K,) their triangulation residuals
    surface: PoolSurface | None
    keypoints: dict                #: counts per image and detector
    ransac: dict                   #: iterations, pre-test figures, Q size ...
    mm_per_px: float
    pool_contour_left: np.ndarray
    messages: list = field(default_factory=list)   #: warnings (calibration, plate, plausibility)
    stage_cpu_seconds: dict = field(default_factory=dict)   #: CPU time per stage (see ``reconstruct``)
    cpu_seconds: float = float("nan")              #: CPU time of the process (all threads) for the pair

    def summary(self) -> dict:
        """The CLI's JSON keys (schema in docs/weld-pool.md); ``warnings`` is always present."""
        return {
            "matches": int(self.matches),
            "inliers": int(self.inliers),
            "inlier_rate": round(float(self.inlier_rate), 4),
            "points": int(self.points),
            "depth_mm": _r(self.depth_mm),
            "width_mm": _r(self.width_mm),
            "length_mm": _r(self.length_mm),
            "seconds": round(float(self.seconds), 4),
            "warnings": [str(m) for m in self.messages],
        }


def _r(v: float, nd: int = 4) -> float | None:
    return None if v is None or not np.isfinite(v) else round(float(v), nd)


@dataclass
class _Side:
    pre: Preprocessed
    kp: Keypoints
    desc: np.ndarray
    t_pre: float
    t_det: float
    t_desc: float
    grey_raw: np.ndarray
    cpu: tuple[float, float, float] = (0.0, 0.0, 0.0)   #: thread CPU time of pre-process, detect, describe


def _process_image(img: np.ndarray, cfg: PoolConfig, what: str, detectors: dict | None = None) -> _Side:
    t0, c0 = time.perf_counter(), time.thread_time()
    pre = preprocess(img, glare_dilate_px=cfg.glare_dilate_px, what=what)
    t1, c1 = time.perf_counter(), time.thread_time()
    kp = detect(pre.grey, pre.feature_mask, pre.roi, cfg.detectors, detectors)
    t2, c2 = time.perf_counter(), time.thread_time()
    desc, ok = describe(pre, kp, cfg)
    kp = kp.select(np.flatnonzero(ok))
    desc = desc[ok]
    t3, c3 = time.perf_counter(), time.thread_time()
    # the raw grey image (for the guided stage) was made by the pre-processing already
    return _Side(pre, kp, desc, t1 - t0, t2 - t1, t3 - t2, pre.grey_raw, (c1 - c0, c2 - c1, c3 - c2))


def describe(pre: Preprocessed, kp: Keypoints, cfg: PoolConfig) -> tuple[np.ndarray, np.ndarray]:
    """70-d descriptors (Eq. 18) of the keypoints, computed on the ROI crop grown by the
    descriptor window; returns (N, 70) float32 and the valid mask."""
    h, w = pre.grey.shape
    x0, y0, rw, rh = pre.roi
    pad = 48
    a0, b0 = max(0, x0 - pad), max(0, y0 - pad)
    a1, b1 = min(w, x0 + rw + pad), min(h, y0 + rh + pad)
    crop = np.ascontiguousarray(pre.grey[b0:b1, a0:a1])
    sig = kp.sigma_px if cfg.descriptor_scale is None else np.full(len(kp), float(cfg.descriptor_scale))
    d64, ok = surf64(crop, kp.uv_px - [a0, b0], sig)
    c6 = colour6(pre.colour, kp.uv_px, cfg.colour_mode) * np.float32(cfg.colour_weight)
    return np.hstack([d64, c6]).astype(np.float32), ok


def _warp_right(right: np.ndarray, H: np.ndarray) -> np.ndarray:
    h, w = right.shape[:2]
    return cv2.warpPerspective(right, H, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def _apply_H(H: np.ndarray, uv: np.ndarray) -> np.ndarray:
    if len(uv) == 0:
        return np.zeros((0, 2))
    return cv2.perspectiveTransform(np.asarray(uv, np.float64).reshape(-1, 1, 2), H).reshape(-1, 2)


class PoolReconstructor:
    """Reconstruct pool surfaces for one calibration (caches the pre-warp homography, the
    detectors and two worker threads; one pair at a time per reconstructor).

        rec = PoolReconstructor(triangulator_for(PresetStereoCalibration.load(path)))
        result = rec.reconstruct(left_bgr, right_bgr)
    """

    def __init__(self, triangulator: Triangulator, config: PoolConfig | None = None) -> None:
        self.tri = triangulator
        self.cfg = config or PoolConfig()
        if self.cfg.model not in MODELS:
            raise InputError(f"Unknown RANSAC model '{self.cfg.model}'; use one of {', '.join(MODELS)}.")
        self.H = reference_homography(triangulator, self.cfg.z_ref_mm) if self.cfg.prewarp else np.eye(3)
        if self.cfg.prewarp:
            self.sens_px_per_mm, self.epi_dir = parallax_px_per_mm(triangulator, self.H, self.cfg.z_ref_mm)
        else:
            self.sens_px_per_mm, self.epi_dir = float("nan"), np.array([1.0, 0.0])
        # one-time set-up (not part of a pair's time): OpenCV detectors, one set per image side
        # (the two sides run concurrently), and the two worker threads
        self._det = {side: make_cv_detectors(self.cfg.detectors) for side in ("left", "right")}
        # plausibility of a preset calibration (target record, square pixels): warnings that
        # every result of this reconstructor carries (core.stereo.plausibility)
        cal = getattr(triangulator, "cal", None)
        self.calibration_warnings: list[str] = (
            calibration_warnings(cal, f"The stereo calibration '{triangulator.name}'")
            if self.cfg.check_calibration and cal is not None else [])
        self._pool = ThreadPoolExecutor(max_workers=2) if self.cfg.threads else None
        if self._pool is not None:
            for f in [self._pool.submit(time.sleep, 0.01) for _ in range(2)]:
                f.result()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    @property
    def dd_px(self) -> float:
        """Length tolerance of the pre-processing model (px)."""
        if self.cfg.dd_px is not None:
            return float(self.cfg.dd_px)
        if np.isfinite(self.sens_px_per_mm):
            return float(max(13.0, self.cfg.height_window_mm * self.sens_px_per_mm))
        return 13.0

    # ------------------------------------------------------------------ the pair
    def putative_matches(self, left: np.ndarray, right: np.ndarray, ratio: float | None = None) -> dict:
        """Stages 1-4 only (pre-process, pre-warp, detect, describe, match) with an optional
        other ratio: {"uv_left", "uv_right", "uv_right_warped", "ratio", "features_left",
        "features_right"} (pixels as in ``PoolResult``). For benchmarks of the RANSAC stage."""
        left8, right8 = to_bgr8(left, "left image"), to_bgr8(right, "right image")
        right_w = _warp_right(right8, self.H) if self.cfg.prewarp else right8
        L = _process_image(left8, self.cfg, "left image", self._det["left"])
        R = _process_image(right_w, self.cfg, "right image", self._det["right"])
        m = match_ratio(L.desc, R.desc, self.cfg.ratio if ratio is None else ratio)
        uv_rw = R.kp.uv_px[m.right]
        return {"uv_left": L.kp.uv_px[m.left], "uv_right": _apply_H(self.H, uv_rw) if self.cfg.prewarp else uv_rw,
                "uv_right_warped": uv_rw, "ratio": m.ratio, "features_left": len(L.kp), "features_right": len(R.kp)}

    def reconstruct(self, left: np.ndarray, right: np.ndarray, progress: Progress | None = None,
                    names: tuple[str, str] = ("left image", "right image")) -> PoolResult:
        """Reconstruct the pool from one synchronised pair (BGR or grey, uint8/uint16).

        Times: ``stage_seconds`` wall time per stage (the per-image stages of the two images run
        concurrently: the longer side); ``stage_cpu_seconds`` CPU time per stage: the process CPU
        time (all threads) for the sequential stages, the sum of the two worker threads' CPU for
        the per-image stages (OpenCV's own helper threads, if any, are counted in ``cpu_seconds``
        only); ``cpu_seconds`` the process CPU time of the whole pair (all threads).
        """
        cfg = self.cfg
        t_start, c_start = time.perf_counter(), time.process_time()
        st: dict[str, float] = {}
        cs: dict[str, float] = {}
        clock = [time.perf_counter(), time.process_time()]

        def lap(name: str) -> None:
            t, c = time.perf_counter(), time.process_time()
            st[name], cs[name] = t - clock[0], c - clock[1]
            clock[:] = [t, c]

        left = np.asarray(left)
        right = np.asarray(right)
        if left.ndim < 2 or right.ndim < 2:
            raise InputError(f"The {names[0]} or the {names[1]} is not an image.")
        if left.shape[:2] != right.shape[:2]:
            raise InputError(
                f"The {names[0]} is {left.shape[1]}x{left.shape[0]} px but the {names[1]} is "
                f"{right.shape[1]}x{right.shape[0]} px; a synchronised pair comes from two cameras "
                "at the same resolution. Check that the files belong together.")
        size = (left.shape[1], left.shape[0])
        if tuple(self.tri.image_size) != size:
            raise CompatibilityError(
                f"The images are {size[0]}x{size[1]} px but the stereo calibration '{self.tri.name}' was "
                f"made for {self.tri.image_size[0]}x{self.tri.image_size[1]} px. Use the calibration of "
                "these cameras at this resolution (same region of interest), or recalibrate.")
        report(progress, 0.0, "pre-processing")
        left8 = to_bgr8(left, names[0])
        right8 = to_bgr8(right, names[1])
        right_w = _warp_right(right8, self.H) if cfg.prewarp else right8
        lap("warp")
        L, R = self._sides(left8, right_w, names)
        # per-image stages ran concurrently: report their wall share (max of the two sides) and
        # the CPU of both threads
        for k, key in enumerate(("preprocess", "detect", "describe")):
            st[key] = max((L.t_pre, L.t_det, L.t_desc)[k], (R.t_pre, R.t_det, R.t_desc)[k])
            cs[key] = L.cpu[k] + R.cpu[k]
        clock[:] = [time.perf_counter(), time.process_time()]
        kcounts = {"left": {**L.kp.counts, "described": len(L.kp)}, "right": {**R.kp.counts, "described": len(R.kp)}}
        for side, S, nm in (("left", L, names[0]), ("right", R, names[1])):
            if len(S.kp) < cfg.min_keypoints:
                raise NoSurfaceError(
                    f"Only {len(S.kp)} features were found in the {nm} (at least {cfg.min_keypoints} are "
                    "needed): the pair shows no usable texture (no oxide particles or pool edge visible, "
                    "over- or under-exposed, or the arc hides the pool). No surface was reconstructed.")
        if cfg.check_order and _same_picture(left8, right8):
            raise PairOrderError(
                f"The {names[0]} and the {names[1]} are the same picture: a stereo pair needs the left camera's "
                "and the right camera's image taken at the same instant. No surface was reconstructed.")
        report(progress, 0.5, "matching")
        m = match_ratio(L.desc, R.desc, cfg.ratio)
        lap("match")
        uv_l = L.kp.uv_px[m.left]
        uv_rw = R.kp.uv_px[m.right]                   # pre-warped right frame
        uv_r = _apply_H(self.H, uv_rw) if cfg.prewarp else uv_rw
        n_m = len(m)
        if n_m < cfg.min_matches:
            self._raise_if_swapped(left8, right8, n_m, names)
            hint = (" or the calibration belongs to another rig (the pre-warp then misaligns the images)"
                    if cfg.prewarp else "")
            raise NoSurfaceError(
                f"Only {n_m} feature matches between the {names[0]} and the {names[1]} (at least "
                f"{cfg.min_matches} are needed): the images show different scenes, too little texture{hint}. "
                "No surface was reconstructed.")
        report(progress, 0.6, "eliminating mismatches")
        rr = self._ransac(uv_l, uv_r, uv_rw, m)
        lap("ransac")
        inl = rr.inliers
        n_inl = int(inl.sum())
        # candidate point pairs: the inliers, refined and densified by the guided stage
        seeds_l, seeds_rw, seeds_r = uv_l[inl], uv_rw[inl], uv_r[inl]
        pl, pr, src = seeds_l, seeds_r, np.ones(n_inl, int)
        if cfg.guided and rr.model is not None and n_inl >= cfg.guided_config.min_seeds:
            report(progress, 0.7, "guided matching")
            g = guided_pairs(L.grey_raw, R.grey_raw, seeds_l, seeds_rw, L.pre.feature_mask, L.pre.roi,
                             cfg.guided_config)
            g_r = _apply_H(self.H, g.uv_right_warped) if cfg.prewarp else g.uv_right_warped
            if len(g_r):
                # epipolar check against the RANSAC model (a homography cannot describe the
                # curved pool, so with the paper's model only the calibration checks apply)
                if cfg.model in ("fundamental", "affine"):
                    keep = model_errors(cfg.model, rr.model[None], g.uv_left, g_r)[0] < cfg.threshold_px
                else:
                    keep = np.ones(len(g_r), bool)
                gl, gr, gs = g.uv_left[keep], g_r[keep], g.is_seed[keep]
            else:
                gl, gr, gs = np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, bool)
            # seeds that the tracker refined are replaced; the others stay as matched
            refined = np.zeros(n_inl, bool)
            if len(gl):
                from scipy.spatial import cKDTree
                d, j = cKDTree(gl[gs]).query(seeds_l, distance_upper_bound=0.5) if gs.any() else (np.full(n_inl, np.inf), None)
                refined = np.isfinite(d)
            keep_seed = ~refined if cfg.keep_unrefined else np.zeros(n_inl, bool)
            pl = np.concatenate([gl, seeds_l[keep_seed]])
            pr = np.concatenate([gr, seeds_r[keep_seed]])
            src = np.concatenate([np.where(gs, 0, 2), np.ones(int(keep_seed.sum()), int)])
            lap("guided")
        report(progress, 0.75, "triangulating")
        tr = self.tri.triangulate(pl, pr)
        z = tr.xyz[:, 2]
        with np.errstate(invalid="ignore"):
            ok = tr.valid & (tr.residual_mm <= cfg.max_residual_mm) & (z >= cfg.height_range_mm[0]) & (z <= cfg.height_range_mm[1])
        lap("triangulate")
        seed = src != 2
        n_seed, n_seed_ok = int(seed.sum()), int((ok & seed).sum())
        xyz = tr.xyz[ok]
        res = tr.residual_mm[ok]
        pl, pr, src = pl[ok], pr[ok], src[ok]
        messages: list[str] = list(self.calibration_warnings)
        if n_seed >= cfg.min_points and n_seed_ok < cfg.min_consistent_fraction * n_seed:
            self._raise_if_swapped(left8, right8, n_m, names, n_consistent=n_seed_ok)
            med = float(np.nanmedian(tr.residual_mm[seed])) if np.any(tr.valid[seed]) else float("nan")
            raise CompatibilityError(
                f"Only {n_seed_ok} of {n_seed} consistent matches triangulate inside the calibrated volume "
                f"with a residual below {cfg.max_residual_mm:g} mm (median residual "
                f"{'outside the volume' if not np.isfinite(med) else f'{med:.3f} mm'}): the stereo calibration "
                f"'{self.tri.name}' does not fit this camera pair (another rig, or the cameras moved). "
                "Use the calibration of this rig or recalibrate.")
        if len(xyz) < cfg.min_points:
            raise NoSurfaceError(
                f"Only {len(xyz)} matched points survived mismatch elimination and triangulation (at least "
                f"{cfg.min_points} are needed): too little texture on the pool. No surface was reconstructed.")
        report(progress, 0.85, "surface")
        mm_px = _mm_per_px(pl, xyz)
        region = L.pre.pool_region
        if region is not None and region.any():
            # the glowing pool, grown 4 px, without the surroundings of the arc glare: the arc
            # column's glow also brightens plate pixels beyond the far rim
            k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9))
            reg = cv2.dilate(region.astype(np.uint8), k) > 0
            if L.pre.glare.any():
                reg &= ~_dilate_disc(L.pre.glare, cfg.arc_margin_px)
            iu = np.clip(np.rint(pl[:, 0]).astype(int), 0, size[0] - 1)
            iv = np.clip(np.rint(pl[:, 1]).astype(int), 0, size[1] - 1)
            in_pool = reg[iv, iu]
        else:
            in_pool = np.ones(len(xyz), bool)
        surf = reconstruct_surface(xyz, mm_px, cfg.surface, in_pool)
        plate = ~in_pool & (surf.weight > 0.05)
        if plate.sum() >= 30:
            zp = float(np.median(xyz[plate, 2]))
            if abs(zp - cfg.surface.plate_z_mm) > 0.15:
                messages.append(
                    f"The plate around the pool lies at z = {zp:+.2f} mm, not at the depth reference z = "
                    f"{cfg.surface.plate_z_mm:+.2f} mm: check that the calibration's origin was set at the plate "
                    "surface (the depth is measured from the reference).")
        messages += pool_warnings(surf.depth_mm, surf.width_mm, surf.length_mm, cfg.limits)
        lap("surface")
        seconds = time.perf_counter() - t_start
        cpu = time.process_time() - c_start
        report(progress, 1.0, "done")
        return PoolResult(
            matches=n_m, inliers=n_inl, inlier_rate=n_inl / n_m if n_m else 0.0, points=len(xyz),
            depth_mm=surf.depth_mm, width_mm=surf.width_mm, length_mm=surf.length_mm, seconds=seconds,
            stage_seconds=st, uv_left=uv_l, uv_right=uv_r, inlier_mask=inl, point_uv_left=pl,
            point_uv_right=pr, point_source=src, xyz_mm=xyz, residual_mm=res, surface=surf, keypoints=kcounts,
            ransac={"method": cfg.ransac, "model": cfg.model, "iterations": rr.iterations,
                    "pretest_passed": rr.pretest_passed, "n_q": rr.n_q, "dd_px": self.dd_px,
                    "seconds": rr.seconds, **{k: v for k, v in rr.stats.items() if np.isscalar(v)}},
            mm_per_px=mm_px, pool_contour_left=L.pre.pool_contour, messages=messages,
            stage_cpu_seconds=cs, cpu_seconds=cpu,
        )

    def _sides(self, left8: np.ndarray, right_w: np.ndarray, names: tuple[str, str]) -> tuple[_Side, _Side]:
        """Pre-process, detect and describe both images (concurrently with the worker threads)."""
        cfg = self.cfg
        if self._pool is not None:
            fl = self._pool.submit(_process_image, left8, cfg, names[0], self._det["left"])
            fr = self._pool.submit(_process_image, right_w, cfg, names[1], self._det["right"])
            return fl.result(), fr.result()
        return (_process_image(left8, cfg, names[0], self._det["left"]),
                _process_image(right_w, cfg, names[1], self._det["right"]))

    def _raise_if_swapped(self, left8: np.ndarray, right8: np.ndarray, n_given: int, names: tuple[str, str],
                          n_consistent: int | None = None) -> None:
        """Called when the pair failed: match it once more with left and right exchanged (the
        given right image as the left one, the given left image pre-warped as the right one);
        when that order matches several times better, raise PairOrderError (one extra pass of
        the per-image stages, on the failure path only)."""
        cfg = self.cfg
        if not (cfg.check_order and cfg.prewarp):
            return
        left_w = _warp_right(left8, self.H)
        L, R = self._sides(right8, left_w, (names[1], names[0]))
        if len(L.kp) < cfg.min_keypoints or len(R.kp) < cfg.min_keypoints:
            return
        n_swapped = len(match_ratio(L.desc, R.desc, cfg.ratio))
        if n_swapped >= max(2 * cfg.min_matches, 3 * n_given):
            given = f"{n_given} in the given order" if n_consistent is None else \
                f"{n_given} in the given order, of which only {n_consistent} triangulate consistently"
            raise PairOrderError(
                f"The left and right images look swapped: with the {names[1]} as the left image and the {names[0]} "
                f"as the right one, {n_swapped} features match ({given}). Give the left camera's image as the left "
                "image and the right camera's image as the right one; if they are given right, the calibration has "
                "its left and right cameras exchanged (recalibrate). No surface was reconstructed.")

    def _ransac(self, uv_l: np.ndarray, uv_r: np.ndarray, uv_rw: np.ndarray, m: Matches) -> RansacResult:
        cfg = self.cfg
        if cfg.ransac == "improved":
            kw = dict(model=cfg.model, threshold_px=cfg.threshold_px, n_sample=cfg.n_sample, t_p_px=cfg.t_p_px,
                      confidence=cfg.confidence, max_iterations=cfg.max_iterations, seed=cfg.seed)
            if cfg.preprocess_model:
                return improved_ransac(uv_l, uv_r, uv_l, uv_rw, dk=cfg.dk, dd_px=self.dd_px,
                                       top_fraction=cfg.top_fraction, min_len_px=cfg.min_len_px, **kw)
            return pretested_ransac(uv_l, uv_r, **kw)
        if cfg.ransac == "traditional":
            return pretested_ransac(uv_l, uv_r, cfg.model, cfg.threshold_px, pretest=False,
                                    confidence=cfg.confidence, max_iterations=cfg.max_iterations, seed=cfg.seed)
        if cfg.ransac.startswith("opencv:"):
            return opencv_ransac(uv_l, uv_r, cfg.ransac.split(":", 1)[1], cfg.model, cfg.threshold_px,
                                 cfg.confidence, order=np.argsort(m.ratio))
        raise InputError(f"Unknown RANSAC variant '{cfg.ransac}'; use improved, traditional or opencv:<METHOD>.")


def _dilate_disc(mask: np.ndarray, radius_px: int) -> np.ndarray:
    """``mask`` (bool) dilated by an elliptical (disc) element of radius ``radius_px``: the same
    as cv2.dilate on the whole image, computed on the bounding box of the mask grown by the
    radius only (a large element costs ~4 ms on a whole 600 x 500 image)."""
    m = mask.astype(np.uint8)
    out = np.zeros(mask.shape, bool)
    x, y, w, h = cv2.boundingRect(m)
    if w == 0 or h == 0:
        return out
    r = int(radius_px)
    H, W = mask.shape
    x0, y0, x1, y1 = max(0, x - r), max(0, y - r), min(W, x + w + r), min(H, y + h + r)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    out[y0:y1, x0:x1] = cv2.dilate(m[y0:y1, x0:x1], k, borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0
    return out


def _same_picture(a: np.ndarray, b: np.ndarray, tol_dn: float = 1.0) -> bool:
    """True when two uint8 images are the same picture (mean absolute difference below
    ``tol_dn``, which also catches a re-encoded copy)."""
    if a.shape != b.shape:
        return False
    if np.array_equal(a, b):
        return True
    return float(cv2.absdiff(a, b).mean()) < tol_dn


def _mm_per_px(uv: np.ndarray, xyz: np.ndarray) -> float:
    """Image scale at the pool: sqrt(|det|) of the least-squares affine map left px -> world (x, y)."""
    if len(uv) < 3:
        return 0.035
    A = np.column_stack([uv, np.ones(len(uv))])
    sol, *_ = np.linalg.lstsq(A, xyz[:, :2], rcond=None)
    J = sol[:2].T
    return float(np.sqrt(abs(np.linalg.det(J)))) or 0.035


def reconstruct_pool(left: np.ndarray, right: np.ndarray, calibration, config: PoolConfig | None = None,
                     progress: Progress | None = None) -> PoolResult:
    """One-shot convenience: ``calibration`` is a preset or classical stereo calibration, or a
    Triangulator."""
    rec = PoolReconstructor(triangulator_for(calibration), config)
    try:
        return rec.reconstruct(left, right, progress)
    finally:
        rec.close()
