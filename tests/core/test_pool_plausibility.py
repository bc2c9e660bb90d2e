"""Plausibility checks of the weld-pool reconstruction: GMAW pool limits and the square-pixel
check of a preset calibration against the simulated rig (whose cameras have square pixels)."""
from __future__ import annotations

import numpy as np
import pytest

from core.stereo.plausibility import (
    PoolLimits, fit_camera_intrinsics, pixel_shape, pool_warnings, square_pixel_pitch_factor,
)


def test_pool_limits_flag_a_stretched_pool_only():
    # the simulator's pool (truth of pair 0) passes; the QA's 2 mm-pitch result does not
    assert pool_warnings(1.364, 8.47, 12.18) == []
    w = pool_warnings(2.70, 8.52, 24.58)
    assert len(w) == 1 and "depth/width 0.32" in w[0] and "length/width 2.88" in w[0]
    assert pool_warnings(float("nan"), float("nan"), float("nan")) == []
    lim = PoolLimits().with_limit("depth_to_width=:0.4").with_limit("length_to_width=0.5:")
    assert lim.depth_to_width == (None, 0.4) and lim.length_to_width == (0.5, None)
    assert pool_warnings(2.70, 8.52, 24.58, lim) == []
    for bad in ("depth", "depth=1", "nope=1:2", "depth_mm=a:b", "depth_mm=3:1"):
        with pytest.raises(ValueError):
            PoolLimits().with_limit(bad)


def test_square_pixel_check_recovers_the_true_pitch():
    from core.sim.stereo_rig import default_rig

    rig = default_rig()
    rng = np.random.default_rng(0)
    a, b = rng.integers(-15, 16, 3000), rng.integers(-20, 21, 3000)
    y = rng.uniform(-10, 10, 3000)
    true_pitch = 1.0
    X = np.column_stack([a * true_pitch, y, b * true_pitch])
    from core.camera import apply_T

    Ms = []
    for cam, T in ((rig.left, rig.T_left_world), (rig.right, rig.T_right_world)):
        uv = cam.project(apply_T(T, X))
        M, rms = fit_camera_intrinsics(X, uv)
        aspect, skew = pixel_shape(M)
        assert abs(aspect) < 2e-3 and abs(skew) < 2e-3 and rms < 1.0      # mild lens distortion only
        # the same dots believed 2 mm apart: the fitted camera needs skewed, non-square pixels
        Mb, _ = fit_camera_intrinsics(X * [2, 1, 2], uv)
        ab, sb = pixel_shape(Mb)
        assert max(abs(ab), abs(sb)) > 0.05
        Ms.append(Mb)
    assert square_pixel_pitch_factor(Ms) == pytest.approx(0.5, rel=0.01)
