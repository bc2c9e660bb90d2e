"""Image sensor model: optics blur, exposure, shot and read noise, quantisation, saturation.

``expose`` works in float32 on one working image and two scratch buffers reused between calls
(per thread), so a 1280x1024 frame costs a few full-image passes; the arithmetic is the same,
operation by operation, as the straightforward version kept as ``_expose_reference`` (the results
are bit-identical for the same generator state). The noise draws can be made ahead of time
(``draw_normals``, e.g. in a worker thread while the radiance renders) and passed to
``expose_with_normals``.
"""
from __future__ import annotations

import threading

import cv2
import numpy as np

_scratch = threading.local()


def _buffers(shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Two float32 scratch images of ``shape``, reused between calls of the same thread."""
    bufs = getattr(_scratch, "bufs", None)
    if bufs is None or bufs[0].shape != shape:
        bufs = (np.empty(shape, np.float32), np.empty(shape, np.float32))
        _scratch.bufs = bufs
    return bufs


def expose(
    radiance: np.ndarray,
    rng: np.random.Generator | None = None,
    full_well_e: float = 10000.0,
    read_noise_dn: float = 1.5,
    blur_sigma_px: float = 0.0,
    gain: float = 1.0,
    black_level_dn: float = 2.0,
    bit_depth: int = 8,
    shot_noise: bool = True,
) -> np.ndarray:
    """Turn a radiance image into sensor counts.

    Args:
        radiance: float image (H, W) or (H, W, 3); 1.0 = saturation at gain 1.
        rng: random generator (None gives a noiseless image, useful for ground-truth checks).
        full_well_e: electrons at saturation (sets the shot-noise level).
        read_noise_dn: Gaussian read noise sigma in output counts (DN).
        blur_sigma_px: Gaussian optics/defocus blur sigma in px, applied before noise.
        gain: exposure x gain multiplier.
        black_level_dn: offset added before quantisation.
        bit_depth: 8 gives uint8, 10-16 gives uint16.

    Returns:
        uint8 or uint16 image, clipped at the maximum count (saturation). Noise: Gaussian with
        variance ``signal_dn * max_dn / full_well_e + read_noise_dn**2`` (DN^2) per pixel, where
        signal_dn = max_dn * gain * (blurred) radiance; one ``rng.standard_normal(dtype=float32)``
        draw per pixel (and channel).
    """
    normals = None
    if rng is not None:
        normals = _buffers(np.shape(radiance))[0]
        rng.standard_normal(dtype=np.float32, out=normals)
    return expose_with_normals(radiance, normals, full_well_e, read_noise_dn, blur_sigma_px, gain,
                               black_level_dn, bit_depth, shot_noise)


def draw_normals(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """The standard-normal draws ``expose(radiance, rng)`` takes, as a new float32 array of ``shape``
    (to draw them ahead, e.g. in another thread while the radiance is rendered)."""
    out = np.empty(shape, np.float32)
    rng.standard_normal(dtype=np.float32, out=out)
    return out


def expose_with_normals(
    radiance: np.ndarray,
    normals: np.ndarray | None,
    full_well_e: float = 10000.0,
    read_noise_dn: float = 1.5,
    blur_sigma_px: float = 0.0,
    gain: float = 1.0,
    black_level_dn: float = 2.0,
    bit_depth: int = 8,
    shot_noise: bool = True,
) -> np.ndarray:
    """``expose`` with the noise's standard-normal draws given: ``normals`` float32 of the
    radiance's shape (overwritten), e.g. from ``draw_normals(rng, shape)``, or None for a noiseless
    image. ``expose_with_normals(r, draw_normals(rng, r.shape), ...)`` equals ``expose(r, rng, ...)``.
    """
    src = np.asarray(radiance)
    max_dn = float(2**bit_depth - 1)
    # working image (float32, owned by us): gain, blur, clip at 0 - same operations as the reference
    if blur_sigma_px > 0:
        img = np.ascontiguousarray(src, dtype=np.float32)
        if gain != 1.0:
            img = img * np.float32(gain)
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma_px)
    else:
        img = src.astype(np.float32, copy=True)
        if gain != 1.0:
            img *= np.float32(gain)
    np.maximum(img, np.float32(0), out=img)
    if normals is not None:
        if normals.shape != img.shape or normals.dtype != np.float32:
            raise ValueError(f"normals must be float32 of shape {img.shape}, got {normals.dtype} {normals.shape}")
        sd = _buffers(img.shape)[1]
        # Shot noise (Gaussian approximation of Poisson, sigma^2 = signal in electrons) and read
        # noise combined in one draw: var_dn = signal_dn * max_dn / full_well + read^2.
        if shot_noise and full_well_e > 0:
            np.multiply(img, np.float32(max_dn * max_dn / full_well_e), out=sd)
            sd += np.float32(read_noise_dn**2)
        else:
            sd.fill(np.float32(read_noise_dn**2))
        np.sqrt(sd, out=sd)
        normals *= sd
    img *= np.float32(max_dn)
    img += np.float32(black_level_dn)
    if normals is not None:
        img += normals
    np.rint(img, out=img)
    np.clip(img, 0, max_dn, out=img)
    return img.astype(np.uint8 if bit_depth <= 8 else np.uint16)


def _expose_reference(
    radiance: np.ndarray,
    rng: np.random.Generator | None = None,
    full_well_e: float = 10000.0,
    read_noise_dn: float = 1.5,
    blur_sigma_px: float = 0.0,
    gain: float = 1.0,
    black_level_dn: float = 2.0,
    bit_depth: int = 8,
    shot_noise: bool = True,
) -> np.ndarray:
    """The straightforward (slower) version of ``expose``, kept to test that it gives the same counts."""
    img = np.asarray(radiance, np.float32) * np.float32(gain)
    if blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma_px)
    max_dn = float(2**bit_depth - 1)
    img = np.clip(img, 0, None)
    dn = img * np.float32(max_dn) + np.float32(black_level_dn)
    if rng is not None:
        var = np.full(img.shape, np.float32(read_noise_dn**2), np.float32)
        if shot_noise and full_well_e > 0:
            var += img * np.float32(max_dn * max_dn / full_well_e)
        dn = dn + rng.standard_normal(img.shape, dtype=np.float32) * np.sqrt(var)
    dn = np.clip(np.rint(dn), 0, max_dn)
    return dn.astype(np.uint8 if bit_depth <= 8 else np.uint16)
