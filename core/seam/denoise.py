"""Denoising matched to the identified noise type (paper 003, section 3).

The paper found the welding images' noise Gaussian and chose the **bilateral** filter over a
Gaussian blur because it keeps the edges of the tungsten needle and the weld pool. Impulsive
(salt-and-pepper) noise gets a 3x3 median first, which removes isolated outliers that a
bilateral filter would keep, then the bilateral filter.

Only regions are filtered (the arc ROI and the seam search band), never the whole frame:
that is what keeps the pipeline within its per-frame budget.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class DenoiseParams:
    """Bilateral filter: neighbourhood diameter (px), range sigma (DN), space sigma (px)."""

    diameter_px: int = 5
    sigma_color_dn: float = 20.0
    sigma_space_px: float = 2.0
    median_ksize: int = 3
    gaussian_sigma_px: float = 1.0


def bilateral(img: np.ndarray, p: DenoiseParams = DenoiseParams()) -> np.ndarray:
    """Edge-preserving bilateral filter (the paper's choice for Gaussian noise)."""
    return cv2.bilateralFilter(np.ascontiguousarray(img), p.diameter_px, p.sigma_color_dn, p.sigma_space_px)


def gaussian(img: np.ndarray, p: DenoiseParams = DenoiseParams()) -> np.ndarray:
    """Plain Gaussian blur (the paper's rejected alternative, kept for comparison)."""
    return cv2.GaussianBlur(img, (0, 0), p.gaussian_sigma_px)


def median(img: np.ndarray, p: DenoiseParams = DenoiseParams()) -> np.ndarray:
    """Median filter for impulsive noise."""
    return cv2.medianBlur(np.ascontiguousarray(img), p.median_ksize)


def denoise(img: np.ndarray, noise_kind: str = "gaussian", method: str = "auto",
            params: DenoiseParams = DenoiseParams()) -> np.ndarray:
    """Denoise an image region.

    Args:
        img: grey uint8/uint16 region.
        noise_kind: from ``core.seam.noise_type.identify_noise`` ("gaussian", "salt_pepper", "none").
        method: "auto" (matched to ``noise_kind``), "bilateral", "gaussian", "median" or "none".

    An empty region (e.g. an ROI outside the image) is returned as it is.
    """
    if img.size == 0:
        return img
    if method == "auto":
        if noise_kind == "salt_pepper":
            return bilateral(median(img, params), params)
        if noise_kind == "none":
            return img
        return bilateral(img, params)
    if method == "bilateral":
        return bilateral(img, params)
    if method == "gaussian":
        return gaussian(img, params)
    if method == "median":
        return median(img, params)
    if method == "none":
        return img
    raise ValueError(f"unknown denoise method {method!r}")
