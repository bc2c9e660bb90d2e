"""SURF + BRISK + KAZE keypoints combined, as paper 002 section 5 does.

* SURF fast-Hessian (``core.stereo.fast_hessian``, written here): blobs spread evenly over the
  pool (the oxide particles);
* BRISK (OpenCV, ``cv2.xfeatures2d.BRISK_create``): corners with scale invariance, the paper's
  choice for the pool edge profile;
* KAZE (OpenCV, ``cv2.xfeatures2d.KAZE_create``): nonlinear-scale-space blobs that survive on
  smooth, low-contrast areas.

The three sets are pooled and near-duplicates (two detectors firing on the same spot: centres
closer than ``merge_px`` and scales within a factor 2) are merged, keeping the first by the
order SURF, KAZE, BRISK: a duplicate in the other image would make the ratio test of the
matcher reject the true match (the best and second-best candidates would be the same point).
Detection runs inside the pre-processed feature mask (the pool ROI without glare), on the ROI
crop only, which is where the time goes.

Scales are reported as a SURF-equivalent sigma (px): SURF sigma = 1.2 L / 9; OpenCV's
``KeyPoint.size`` of KAZE and BRISK is a diameter, converted with sigma = size / ``SIZE_TO_SIGMA``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import threading

import cv2
import numpy as np
from scipy.spatial import cKDTree

from core.stereo.fast_hessian import detect_fast_hessian

#: Detector ids in ``Keypoints.detector``.
SURF, KAZE, BRISK = 0, 1, 2
DETECTOR_NAMES = {SURF: "SURF", KAZE: "KAZE", BRISK: "BRISK"}
#: OpenCV keypoint diameter -> SURF-like sigma (a SURF 9x9 filter, sigma 1.2, has size ~ 9..12).
SIZE_TO_SIGMA = {KAZE: 5.0, BRISK: 7.5}


@dataclass
class DetectorConfig:
    """Which detectors run and their settings (defaults tuned on the simulated pool)."""

    surf: bool = True
    brisk: bool = True
    kaze: bool = True
    surf_threshold: float = 1.5e-4
    surf_octaves: int = 2
    surf_init_step: int = 1
    brisk_threshold: int = 18
    brisk_octaves: int = 0
    kaze_threshold: float = 0.0005
    kaze_octaves: int = 1
    kaze_sublevels: int = 4
    merge_px: float = 1.5
    max_per_detector: int | None = 3000


@dataclass
class Keypoints:
    """Pooled keypoints of one image: positions (N, 2) px, SURF-equivalent sigma (N,) px,
    detector id (N,), response (N,, detector specific)."""

    uv_px: np.ndarray
    sigma_px: np.ndarray
    detector: np.ndarray
    response: np.ndarray
    counts: dict[str, int] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(len(self.uv_px))

    def select(self, idx: np.ndarray) -> "Keypoints":
        return Keypoints(self.uv_px[idx], self.sigma_px[idx], self.detector[idx], self.response[idx],
                         dict(self.counts), dict(self.seconds))


_LOCAL = threading.local()


def _cv_detector(kind: str, *params) -> cv2.Feature2D:
    """Per-thread cache of OpenCV detectors (BRISK_create builds its sampling pattern, ~25 ms;
    a detector object is not shared between threads)."""
    cache = _LOCAL.__dict__.setdefault("detectors", {})
    key = (kind,) + params
    if key not in cache:
        if kind == "kaze":
            cache[key] = cv2.xfeatures2d.KAZE_create(threshold=params[0], nOctaves=params[1], nOctaveLayers=params[2])
        else:
            cache[key] = cv2.xfeatures2d.BRISK_create(thresh=params[0], octaves=params[1])
    return cache[key]


def make_cv_detectors(cfg: "DetectorConfig") -> dict:
    """OpenCV detector objects for ``cfg`` ({"kaze": ..., "brisk": ...}); build them once and pass
    them to ``detect`` (one set per concurrently processed image: they are not shared)."""
    return {"kaze": cv2.xfeatures2d.KAZE_create(threshold=float(cfg.kaze_threshold), nOctaves=int(cfg.kaze_octaves),
                                                nOctaveLayers=int(cfg.kaze_sublevels)),
            "brisk": cv2.xfeatures2d.BRISK_create(thresh=int(cfg.brisk_threshold), octaves=int(cfg.brisk_octaves))}


def _cv_points(kps: list, det_id: int, x0: int, y0: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if not kps:
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    uv = np.array([k.pt for k in kps], float) + [x0, y0]
    sz = np.array([k.size for k in kps], float) / SIZE_TO_SIGMA[det_id]
    rs = np.array([k.response for k in kps], float)
    return uv, sz, rs


def _strongest(uv: np.ndarray, s: np.ndarray, r: np.ndarray, n: int | None):
    if n is None or len(uv) <= n:
        return uv, s, r
    o = np.argsort(-r)[:n]
    return uv[o], s[o], r[o]


def detect(grey: np.ndarray, mask: np.ndarray | None = None, roi: tuple[int, int, int, int] | None = None,
           config: DetectorConfig | None = None, detectors: dict | None = None) -> Keypoints:
    """Detect and pool SURF + KAZE + BRISK keypoints of a grey uint8 image.

    Args:
        grey: HxW uint8 (pre-processed).
        mask: HxW uint8, non-zero where keypoints are allowed.
        roi: (x, y, w, h) crop in which to run the detectors (default: whole image).
        detectors: OpenCV objects from ``make_cv_detectors`` (default: a per-thread cache).
    """
    import time

    cfg = config or DetectorConfig()
    h, w = grey.shape[:2]
    x0, y0, rw, rh = roi if roi is not None else (0, 0, w, h)
    crop = np.ascontiguousarray(grey[y0:y0 + rh, x0:x0 + rw])
    mcrop = None if mask is None else np.ascontiguousarray(mask[y0:y0 + rh, x0:x0 + rw])
    parts = []
    secs: dict[str, float] = {}
    if cfg.surf and min(crop.shape) > 40:
        t = time.perf_counter()
        hk = detect_fast_hessian(crop, threshold=cfg.surf_threshold, octaves=cfg.surf_octaves,
                                 init_step=cfg.surf_init_step, mask=mcrop, max_keypoints=cfg.max_per_detector)
        parts.append((hk.uv_px + [x0, y0], hk.sigma_px, np.full(len(hk), SURF), hk.response))
        secs["surf"] = time.perf_counter() - t
    if cfg.kaze and min(crop.shape) > 40:
        t = time.perf_counter()
        det = (detectors or {}).get("kaze") or _cv_detector("kaze", float(cfg.kaze_threshold), int(cfg.kaze_octaves),
                                                             int(cfg.kaze_sublevels))
        uv, s, r = _cv_points(list(det.detect(crop, mcrop)), KAZE, x0, y0)
        uv, s, r = _strongest(uv, s, r, cfg.max_per_detector)
        parts.append((uv, s, np.full(len(uv), KAZE), r))
        secs["kaze"] = time.perf_counter() - t
    if cfg.brisk and min(crop.shape) > 40:
        t = time.perf_counter()
        det = (detectors or {}).get("brisk") or _cv_detector("brisk", int(cfg.brisk_threshold), int(cfg.brisk_octaves))
        uv, s, r = _cv_points(list(det.detect(crop, mcrop)), BRISK, x0, y0)
        uv, s, r = _strongest(uv, s, r, cfg.max_per_detector)
        parts.append((uv, s, np.full(len(uv), BRISK), r))
        secs["brisk"] = time.perf_counter() - t
    counts = {DETECTOR_NAMES[int(p[2][0])]: len(p[0]) for p in parts if len(p[0])}
    if not parts or sum(len(p[0]) for p in parts) == 0:
        return Keypoints(np.zeros((0, 2)), np.zeros(0), np.zeros(0, int), np.zeros(0), counts, secs)
    uv = np.concatenate([p[0] for p in parts])
    s = np.concatenate([p[1] for p in parts])
    d = np.concatenate([p[2] for p in parts]).astype(int)
    r = np.concatenate([p[3] for p in parts])
    t = time.perf_counter()
    keep = merge_duplicates(uv, s, cfg.merge_px)
    secs["merge"] = time.perf_counter() - t
    kp = Keypoints(uv[keep], s[keep], d[keep], r[keep], counts, secs)
    kp.counts["merged"] = int(len(keep))
    return kp


def merge_duplicates(uv: np.ndarray, sigma: np.ndarray, radius_px: float) -> np.ndarray:
    """Indices to keep so that no two kept points are closer than ``radius_px`` with scales
    within a factor 2; the earlier point of a pair wins (input order = priority)."""
    n = len(uv)
    if n < 2 or radius_px <= 0:
        return np.arange(n)
    pairs = cKDTree(uv).query_pairs(radius_px, output_type="ndarray")
    if len(pairs) == 0:
        return np.arange(n)
    i, j = pairs.min(axis=1), pairs.max(axis=1)
    ratio = sigma[i] / np.maximum(sigma[j], 1e-9)
    dup = (ratio < 2.0) & (ratio > 0.5)
    # The later point of every duplicate pair goes (vectorised; in a chain a~b~c this drops b
    # and c, slightly more than a sequential rule would, which is harmless for matching).
    drop = np.zeros(n, bool)
    drop[j[dup]] = True
    return np.flatnonzero(~drop)
