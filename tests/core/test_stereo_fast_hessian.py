"""Fast-Hessian (SURF) detector: analytic box-filter responses, sub-pixel blob positions, scale
and Laplacian sign, and the vectorised layer against OpenSURF's eight-box formulation."""
from __future__ import annotations

import numpy as np
import pytest

from core.stereo.fast_hessian import (
    _reference_layer, _Sampler, detect_fast_hessian, hessian_layer, integral_image, octave_sizes,
)


def _layer_at_centre(f: np.ndarray, size: int) -> float:
    s = _Sampler(integral_image(f), 120)
    det, _ = hessian_layer(s, size, 1)
    c = f.shape[0] // 2
    return float(det[c, c])


def test_octave_filter_sizes_follow_surf():
    assert octave_sizes(0) == (9, 15, 21, 27)
    assert octave_sizes(1) == (15, 27, 39, 51)
    assert octave_sizes(2) == (27, 51, 75, 99)


def test_box_responses_on_quadratic_images_match_hand_computation():
    # 9x9 filter, lobe l = 3: for f = x^2 the Dxx box gives (sum_{-4..4} x^2 - 3 sum_{-1..1} x^2) * 5 rows
    # = (60 - 6) * 5 = 270, normalised by 81; for f = x*y the four 3x3 Dxy boxes give -144 / 81.
    n = 61
    y, x = np.mgrid[0:n, 0:n].astype(float) - n // 2
    dxx = 270.0 / 81.0
    dxy = -144.0 / 81.0
    assert _layer_at_centre(x * x + y * y, 9) == pytest.approx(dxx * dxx, rel=1e-5)
    assert _layer_at_centre(x * y, 9) == pytest.approx(-0.81 * dxy * dxy, rel=1e-5)   # det = Dxx Dyy - (0.9 Dxy)^2
    assert _layer_at_centre(2 * x * x + 0.5 * y * y, 9) == pytest.approx((2 * dxx) * (0.5 * dxx), rel=1e-5)


@pytest.mark.parametrize("size,step", [(9, 1), (21, 1), (39, 2), (75, 4)])
def test_vectorised_layer_equals_the_eight_box_formulation(rng, size, step):
    img = rng.random((130, 170))
    s = _Sampler(integral_image(img), 110)
    fast, _ = hessian_layer(s, size, step)
    ref = _reference_layer(s, size, step)
    assert fast.shape == ref.shape
    assert np.max(np.abs(fast - ref)) < 1e-4 * max(np.abs(ref).max(), 1e-9)   # float32 second pass


def test_blobs_are_found_at_subpixel_positions_with_growing_scale():
    yy, xx = np.mgrid[0:300, 0:360]
    blobs = [(80.3, 90.7, 2.6), (200.6, 150.2, 3.5), (290.4, 230.55, 6.0)]
    f = np.zeros(xx.shape)
    for u, v, s in blobs:
        f += np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * s * s))
    img = (20 + 200 * f).astype(np.float64) / 255.0
    kp = detect_fast_hessian(img, threshold=1e-3, octaves=3)
    sig = []
    for u, v, s in blobs:
        d = np.hypot(kp.uv_px[:, 0] - u, kp.uv_px[:, 1] - v)
        i = int(np.argmin(d))
        assert d[i] < 0.1, (u, v, kp.uv_px[i])
        assert kp.laplacian[i] == -1            # bright blob: Dxx + Dyy < 0
        sig.append(kp.sigma_px[i])
    assert sig[0] < sig[1] < sig[2]
    assert len(kp) == 3


def test_flat_image_and_mask_give_no_keypoints(rng):
    assert len(detect_fast_hessian(np.full((120, 140), 0.5))) == 0
    img = rng.random((150, 150))
    mask = np.zeros((150, 150), np.uint8)
    mask[:, :75] = 255
    kp = detect_fast_hessian(img, threshold=1e-4, mask=mask)
    assert len(kp) > 0 and np.all(kp.uv_px[:, 0] < 75.5)
    top = detect_fast_hessian(img, threshold=1e-4, max_keypoints=5)
    assert len(top) == 5
