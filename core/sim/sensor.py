"""Image sensor model: optics blur, exposure, shot and read noise, quantisation, saturation."""
from __future__ import annotations

import cv2
import numpy as np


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
        uint8 or uint16 image, clipped at the maximum count (saturation).
    """
    img = np.asarray(radiance, np.float32) * np.float32(gain)
    if blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma_px)
    max_dn = float(2**bit_depth - 1)
    img = np.clip(img, 0, None)
    dn = img * np.float32(max_dn) + np.float32(black_level_dn)
    if rng is not None:
        # Shot noise (Gaussian approximation of Poisson, sigma^2 = signal in electrons) and read
        # noise combined in one draw: var_dn = signal_dn * max_dn / full_well + read^2.
        var = np.full(img.shape, np.float32(read_noise_dn**2), np.float32)
        if shot_noise and full_well_e > 0:
            var += img * np.float32(max_dn * max_dn / full_well_e)
        dn = dn + rng.standard_normal(img.shape, dtype=np.float32) * np.sqrt(var)
    dn = np.clip(np.rint(dn), 0, max_dn)
    return dn.astype(np.uint8 if bit_depth <= 8 else np.uint16)
