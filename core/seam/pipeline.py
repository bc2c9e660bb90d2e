"""The seam-tracking pipeline of paper 003, frame by frame, with confidence and a safe output.

    pipeline = SeamPipeline(load_model(), SeamConfig(mm_per_px=0.023))
    result = pipeline.process(frame)        # SeamResult; result.valid False = hold

Per frame (every stage a function of core/seam/):
 noise type (noise_type.identify_noise, on the seam band) -> matched denoising of the arc ROI
 and the seam band only (denoise.denoise) -> arc centreline U_p (arc.arc_centreline) -> ROI2
 (seam_roi.seam_roi: HOG + LBP + SVM windows, fused) -> seam point (seam_point.seam_point:
 black-hat, Otsu, Canny, three-point curvature n = 3, sub-pixel refinement) -> deviation in px
 and mm (deviation.PixelScale / PlaneScale) -> confidence (weakest stage) -> outlier gate and
 light filter (deviation.DeviationFilter). A frame is **valid** only when its confidence is at
 least ``min_confidence`` and the filter accepted it on a confirmed track; otherwise the result
 says hold and why. Nothing is guessed.

Set-up once per sensor (``setup``): ROI1 from the brightest blob, and the seam search band from
a whole-frame scan of the HOG classifier (the technician confirms both in the GUI, or passes
them). While tracking, the windows are searched around the last ROI2 first (adaptive ROI), the
whole band when that fails.
"""
from __future__ import annotations

import resource
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from core.errors import InputError
from core.frame import Frame
from core.seam.arc import ArcResult, Rect, arc_centreline, clip_rect, locate_arc_roi, to_gray
from core.seam.blas import use_one_cv_blas_thread
from core.seam.denoise import denoise
from core.seam.deviation import (DeviationFilter, FilterParams, PixelScale, arc_quality, frame_confidence,
                                 roi_quality)
from core.seam.model_file import SeamModel
from core.seam.noise_type import NoiseEstimate, identify_noise
from core.seam.seam_point import SeamPointResult, seam_point
from core.seam.seam_roi import STRIDE, WIN_H, WIN_W, SeamRoiResult, band_rect, hog_block_grid, hog_score_map, seam_roi


@dataclass
class SeamConfig:
    """Settings of the seam pipeline (px unless named otherwise)."""

    arc_roi: Rect | None = None           #: ROI1 (x, y, w, h); None = locate on the first frame
    search_roi: Rect | None = None        #: seam search band; None = whole-frame scan on set-up
    mm_per_px: float = 0.023              #: set scale (the paper's), used when no ``scale`` is given
    otsu_r: float = 1.4                   #: improved Otsu multiplier
    curvature_n: int = 3                  #: three-point curvature spacing
    lbp_max_dist_px: float = 100.0        #: LBP windows farther from the HOG centre are dropped
    denoise: str = "auto"                 #: "auto" (matched to the noise type), "bilateral", ...
    min_confidence: float = 0.5           #: below this a frame is held
    search_half_width_px: int = 104       #: band half-width about the arc centreline (set-up)
    search_half_height_px: int = 48       #: band extent above/below the detected windows (set-up)
    track_margin_px: tuple[int, int] = (40, 24)  #: adaptive search around the last ROI2
    gap_px_range: tuple[float, float] = (2.0, 26.0)
    arc_edge: str = "upper"               #: "upper" boundary or all "perimeter" pixels (paper)
    refine_seam: bool = True              #: sub-pixel seam column; False = curvature maximum (paper)
    filter: FilterParams = field(default_factory=FilterParams)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["filter"] = asdict(self.filter)
        return d


@dataclass
class SeamResult:
    """Outcome of one frame. Pixel values are full-image (u, v); deviations positive = seam to
    the image right of the arc centreline."""

    index: int
    t_s: float
    valid: bool                            #: a value may be sent; False = hold
    deviation_mm: float | None             #: filtered deviation (None on hold)
    raw_deviation_mm: float | None         #: this frame's measurement before the filter
    deviation_px: float | None
    confidence: float                      #: 0..1
    arc_u_px: float | None
    seam_u_px: float | None
    seam_v_px: float | None
    seam_tip_u_px: float | None            #: the curvature maximum (paper's seam point)
    roi2: Rect | None
    noise: str
    reason: str                            #: why the frame is held ("" when valid)
    elapsed_ms: float                      #: wall time of this frame in the pipeline
    timings_ms: dict[str, float] = field(default_factory=dict)
    cpu_ms: float | None = None            #: CPU time of the pipeline thread for this frame
    stages: dict[str, Any] | None = None   #: stage data for display (keep_stages=True)

    def to_dict(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if k != "stages"}
        d["roi2"] = list(self.roi2) if self.roi2 else None
        return d


def _thread_cpu_s() -> float:
    """CPU seconds of the calling thread (getrusage: cheaper here than time.thread_time)."""
    r = resource.getrusage(resource.RUSAGE_THREAD)
    return r.ru_utime + r.ru_stime


def _f(x: float) -> float | None:
    return float(x) if x is not None and np.isfinite(x) else None


class SeamPipeline:
    """Stateful per-stream pipeline (ROI set-up, adaptive ROI2, the temporal filter).

    Args:
        model: the seam-window classifiers (``core.seam.model_file.load_model``).
        config: settings.
        scale: a ``PixelScale`` / ``PlaneScale``; default ``PixelScale(config.mm_per_px)``.
    """

    def __init__(self, model: SeamModel, config: SeamConfig | None = None, scale=None) -> None:
        use_one_cv_blas_thread()  # process-wide: OpenCV's own BLAS workers only spin here (core.seam.blas)
        self.model = model
        self.config = config or SeamConfig()
        self.scale = scale or PixelScale(self.config.mm_per_px)
        self.filter = DeviationFilter(self.config.filter)
        self.arc_roi: Rect | None = self.config.arc_roi
        self.search_roi: Rect | None = self.config.search_roi
        self._last_roi2: Rect | None = None
        self._arc_ref: list[float] = []
        self._work: np.ndarray | None = None   # denoised regions (only those are ever read)
        self._checked_shape: tuple | None = None
        self.frames = 0

    # ------------------------------------------------------------------ checks
    def check_rois(self, shape: tuple[int, ...]) -> None:
        """Raise InputError when a set ROI does not lie inside an image of ``shape`` (H, W[, C]).

        ROIs given by hand (``--arc-roi``, ``--search-roi``, the sensor's kept ROIs) are set
        once per sensor; one outside the image means the wrong sensor or a typing error."""
        H, W = shape[:2]
        for name, r, min_wh in (("arc ROI (--arc-roi)", self.arc_roi, (8, 8)),
                                ("seam search band (--search-roi)", self.search_roi, (WIN_W, WIN_H))):
            if r is None:
                continue
            x, y, w, h = (int(v) for v in r)
            if x < 0 or y < 0 or x + w > W or y + h > H:
                raise InputError(f"The {name} {x},{y},{w},{h} (x,y,w,h px) does not lie inside the {W} x {H} px "
                                 f"image: it needs 0 <= x, x + w <= {W}, 0 <= y, y + h <= {H}. Give ROIs for this "
                                 "camera's image size, or leave them out to locate them automatically.")
            if w < min_wh[0] or h < min_wh[1]:
                raise InputError(f"The {name} {x},{y},{w},{h} is smaller than {min_wh[0]} x {min_wh[1]} px "
                                 "(the least the pipeline works on); give a larger one or leave it out.")
        self._checked_shape = tuple(shape[:2])

    # ------------------------------------------------------------------ set-up
    def setup(self, image: np.ndarray) -> tuple[Rect, Rect | None]:
        """Locate ROI1 and the seam search band on one frame (once per sensor).

        Returns (arc_roi, search_roi); search_roi None when no seam window was found (the
        next frames try again).
        """
        gray = to_gray(image)
        if self.arc_roi is None:
            self._arc_ref = []
            self._last_roi2 = None
            self.filter.reset()
            try:
                self.arc_roi = locate_arc_roi(gray)
            except ValueError as exc:
                raise InputError(f"cannot locate the arc in the image ({exc}); set the arc ROI by hand "
                                 "(--arc-roi x,y,w,h) or check that the arc is lit.") from exc
        if self.search_roi is None:
            self.search_roi = self._scan_for_band(gray)
        return self.arc_roi, self.search_roi

    def _scan_for_band(self, gray: np.ndarray) -> Rect | None:
        c = self.config
        H, W = gray.shape
        ax, ay, aw, ah = clip_rect(self.arc_roi, gray.shape)
        y0 = max(0, ay)  # the seam meets the pool below the arc's top
        full = band_rect((0, y0, W, H - y0), gray.shape)
        if full[2] < WIN_W or full[3] < WIN_H or aw <= 0 or ah <= 0:
            return None
        g = denoise(gray[full[1]:full[1] + full[3], full[0]:full[0] + full[2]], identify_noise(gray).kind, c.denoise)
        work = gray.copy()
        work[full[1]:full[1] + full[3], full[0]:full[0] + full[2]] = g
        hs = hog_score_map(hog_block_grid(work, full), self.model.hog_w, self.model.hog_b)
        j, i = np.nonzero(hs > self.model.hog_threshold)
        if len(j) == 0:
            return None
        wy = full[1] + STRIDE * np.median(j)
        u_c = ax + aw / 2.0
        x = int(round(u_c - c.search_half_width_px - WIN_W / 2))
        y = int(round(wy - c.search_half_height_px))
        w = 2 * c.search_half_width_px + WIN_W
        h = WIN_H + 2 * c.search_half_height_px
        return band_rect((x, y, w, h), gray.shape)

    # ------------------------------------------------------------------ per frame
    def process(self, frame: Frame | np.ndarray, t_s: float | None = None, index: int | None = None,
                keep_stages: bool = False) -> SeamResult:
        """Process one frame (a Frame, or an image with its capture time)."""
        t_start = time.perf_counter()
        cpu_start = _thread_cpu_s()
        if isinstance(frame, Frame):
            image, t_s, index = frame.image, frame.t_s, frame.index
        else:
            image = frame
        t_s = float(t_s if t_s is not None else self.frames)
        index = int(index if index is not None else self.frames)
        self.frames += 1
        c = self.config
        tm: dict[str, float] = {}
        gray = to_gray(image)
        stages: dict[str, Any] | None = {} if keep_stages else None

        def lap(name: str, t0: float) -> float:
            t1 = time.perf_counter()
            tm[name] = (t1 - t0) * 1e3
            return t1

        def hold(reason: str, noise: str = "", arc: ArcResult | None = None, roi: SeamRoiResult | None = None,
                 sp: SeamPointResult | None = None, conf: float = 0.0, raw: float | None = None,
                 dpx: float | None = None) -> SeamResult:
            if raw is None:
                self._last_roi2 = None
            return SeamResult(index, t_s, False, None, raw, dpx, conf,
                              _f(arc.u_p_px) if arc and arc.ok else None,
                              _f(sp.u_px) if sp and sp.ok else None, _f(sp.v_px) if sp and sp.ok else None,
                              _f(sp.tip_u_px) if sp and sp.ok else None, roi.roi if roi and roi.ok else None,
                              noise, reason, (time.perf_counter() - t_start) * 1e3, tm,
                              cpu_ms=(_thread_cpu_s() - cpu_start) * 1e3, stages=stages)

        t0 = time.perf_counter()
        if self.arc_roi is None or self.search_roi is None:
            try:
                self.setup(gray)
            except InputError as exc:  # e.g. the arc is not lit yet: hold, try again next frame
                return hold(f"set-up: {exc}")
            t0 = lap("setup", t0)
            if stages is not None:
                stages["setup"] = True
        if self.search_roi is None:
            return hold("set-up: no seam found yet (the search band is not set)")
        arc_roi = clip_rect(self.arc_roi, gray.shape)
        band = band_rect(self.search_roi, gray.shape)
        H, W = gray.shape[:2]
        if arc_roi[2] < 8 or arc_roi[3] < 8:
            return hold(f"arc ROI {tuple(self.arc_roi)} lies outside the {W} x {H} px image")
        if band[2] < WIN_W or band[3] < WIN_H:
            return hold(f"seam search band {tuple(self.search_roi)} lies outside the {W} x {H} px image "
                        "(or is smaller than one window)")

        # --- search region for ROI2 (adaptive: around the last ROI2 when there is one)
        if self._last_roi2 is not None:
            mx, my = c.track_margin_px
            lx, ly = self._last_roi2[0], self._last_roi2[1]
            sx = band[0] + STRIDE * int(round((lx - mx - band[0]) / STRIDE))
            sy = band[1] + STRIDE * int(round((ly - my - band[1]) / STRIDE))
            search = (sx, sy, WIN_W + 2 * mx, WIN_H + 2 * my)
            search = _intersect(search, band)
        else:
            search = band

        # --- noise type and matched denoising (regions only)
        noise: NoiseEstimate = identify_noise(gray, search)
        t0 = lap("noise", t0)
        # only the denoised regions of ``work`` are read below (ROI1; the search region with the
        # margins of the descriptors and of the seam point), so no whole-frame copy is made
        work = self._work
        if work is None or work.shape != gray.shape or work.dtype != gray.dtype:
            work = self._work = np.empty_like(gray)

        def denoise_into(r: Rect) -> None:
            x, y, w, h = r
            if w > 0 and h > 0:
                work[y:y + h, x:x + w] = denoise(gray[y:y + h, x:x + w], noise.kind, c.denoise)

        denoise_into(arc_roi)
        denoise_into(_grow(search, 24, gray.shape))
        t0 = lap("denoise", t0)

        # --- arc centreline
        arc = arc_centreline(work, arc_roi, c.otsu_r, edge=c.arc_edge, keep_mask=keep_stages)
        t0 = lap("arc", t0)
        if stages is not None:
            stages.update(arc=arc, arc_roi=arc_roi, band=band, search=search, noise_estimate=noise)
        if not arc.ok:
            return hold(f"arc: {arc.reason}", noise.kind, arc)
        u_ref = float(np.median(self._arc_ref)) if len(self._arc_ref) >= 5 else None
        q_arc = arc_quality(arc.rms_px, len(arc.edge_points), arc.u_p_px, u_ref)

        # --- ROI2
        roi, maps = seam_roi(work, search, self.model, c.lbp_max_dist_px)
        if not roi.ok and search != band:
            denoise_into(_grow(band, 24, gray.shape))  # the whole band, denoised like the rest
            roi, maps = seam_roi(work, band, self.model, c.lbp_max_dist_px)
            if stages is not None:
                stages["search"] = band
        t0 = lap("roi2", t0)
        if stages is not None:
            stages.update(roi=roi, score_maps=maps)
        if not roi.ok:
            return hold(f"seam ROI: {roi.reason}", noise.kind, arc, roi)
        q_roi = roi_quality(roi.max_hog_score, len(roi.hog_windows))

        # --- seam point
        sp = seam_point(work, roi.roi, c.curvature_n, min_gap_px=c.gap_px_range[0], max_gap_px=c.gap_px_range[1],
                        keep_debug=keep_stages)
        t0 = lap("seam_point", t0)
        if stages is not None:
            stages["seam_point"] = sp
        if not sp.ok:
            return hold(f"seam point: {sp.reason}", noise.kind, arc, roi, sp)
        q_seam = (sp.quality, sp.reason)
        if not c.refine_seam:  # the paper's seam point: the curvature maximum itself
            sp.u_px, sp.v_px = sp.tip_u_px, sp.tip_v_px

        # --- deviation, confidence, filter
        dpx = float(sp.u_px - arc.u_p_px)
        raw = float(self.scale.lateral_mm(sp.u_px, sp.v_px, arc.u_p_px))
        conf, why = frame_confidence({"arc": q_arc, "seam ROI": q_roi, "seam point": q_seam})
        if q_arc[0] >= 0.5:
            self._arc_ref.append(arc.u_p_px)
            del self._arc_ref[:-25]
        self._last_roi2 = roi.roi
        if conf < c.min_confidence:
            return hold(f"low confidence {conf:.2f} ({why})", noise.kind, arc, roi, sp, conf, raw, dpx)
        out = self.filter.update(t_s, raw)
        lap("filter", t0)
        if not out.valid:
            return hold(out.reason, noise.kind, arc, roi, sp, conf if out.accepted else 0.0, raw, dpx)
        return SeamResult(index, t_s, True, float(out.value_mm), raw, dpx, conf, float(arc.u_p_px), float(sp.u_px),
                          float(sp.v_px), float(sp.tip_u_px), roi.roi, noise.kind, "",
                          (time.perf_counter() - t_start) * 1e3, tm,
                          cpu_ms=(_thread_cpu_s() - cpu_start) * 1e3, stages=stages)


def _intersect(a: Rect, b: Rect) -> Rect:
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = min(a[0] + a[2], b[0] + b[2]), min(a[1] + a[3], b[1] + b[3])
    return (x0, y0, max(0, x1 - x0), max(0, y1 - y0))


def _grow(r: Rect, m: int, shape) -> Rect:
    return clip_rect((r[0] - m, r[1] - m, r[2] + 2 * m, r[3] + 2 * m), shape)


def process_images(images: list[np.ndarray], model: SeamModel, config: SeamConfig | None = None,
                   scale=None) -> list[SeamResult]:
    """Independent frames (e.g. ``weldscope seam IMAGE...``): the set-up is shared, the temporal
    filter is not used (each image stands alone; confirmation is off)."""
    cfg = config or SeamConfig()
    cfg = SeamConfig(**{**cfg.__dict__, "filter": FilterParams(mode="none", confirm_frames=1, gate_mm=1e9)})
    pipe = SeamPipeline(model, cfg, scale)
    if images:
        pipe.check_rois(images[0].shape)  # InputError when a given ROI does not fit the image
    out = []
    for i, img in enumerate(images):
        pipe.filter.reset()
        pipe._last_roi2 = None
        out.append(pipe.process(img, t_s=float(i), index=i))
    return out
