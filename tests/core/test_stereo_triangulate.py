"""Triangulation behind one interface: the preset lookup and the true rig model agree on exact
projections; the reference-plane homography and the height sensitivity of the pre-warp."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from core.sim.stereo_rig import default_rig
from core.sim.weld_pool import ideal_preset_calibration
from core.stereo.triangulate import (
    PresetTriangulator, RigTriangulator, parallax_px_per_mm, reference_homography, triangulator_for,
)


@pytest.fixture(scope="module")
def rig_and_cal():
    rig = default_rig()
    return rig, ideal_preset_calibration(rig)


def test_both_triangulators_recover_pool_points(rig_and_cal):
    rig, cal = rig_and_cal
    rng = np.random.default_rng(2)
    P = np.column_stack([rng.uniform(-7, 5, 300), rng.uniform(-5, 5, 300), rng.uniform(-2, 0.8, 300)])
    ul, ur = rig.project(P)
    for tri, tol in ((RigTriangulator(rig), 1e-6), (PresetTriangulator(cal), 0.01)):
        t = tri.triangulate(ul, ur)
        assert t.valid.all()
        assert np.max(np.abs(t.xyz - P)) < tol
        assert np.max(t.residual_mm) < max(tol, 0.005)


def test_mismatches_have_large_residuals(rig_and_cal):
    rig, cal = rig_and_cal
    P = np.array([[0.0, 0.0, -1.0], [2.0, 1.0, -0.5]])
    ul, ur = rig.project(P)
    t = PresetTriangulator(cal).triangulate(ul, ur + [0.0, 3.0])      # 3 px off the epipolar line
    assert np.all(t.residual_mm[t.valid] > 0.05) or not t.valid.any()


def test_reference_homography_and_sensitivity(rig_and_cal):
    rig, cal = rig_and_cal
    for tri in (RigTriangulator(rig), PresetTriangulator(cal)):
        H = reference_homography(tri, -0.5)
        g = np.mgrid[-6:6.1:1.5, -4:4.1:1.0].reshape(2, -1).T
        P = np.column_stack([g, np.full(len(g), -0.5)])
        ul, ur = rig.project(P)
        pr = cv2.perspectiveTransform(ul.reshape(-1, 1, 2), H).reshape(-1, 2)
        assert np.max(np.linalg.norm(pr - ur, axis=1)) < 0.1
        s, d = parallax_px_per_mm(tri, H, -0.5)
        assert 20 < s < 32 and abs(np.linalg.norm(d) - 1) < 1e-9
        # the sensitivity predicts the parallax of a point 1 mm higher
        P1 = P + [0, 0, 1.0]
        ul1, ur1 = rig.project(P1)
        back = cv2.perspectiveTransform(ur1.reshape(-1, 1, 2), np.linalg.inv(H)).reshape(-1, 2)
        assert np.median(np.linalg.norm(back - ul1, axis=1)) == pytest.approx(s, rel=0.05)


def test_triangulator_for_wraps_calibrations(rig_and_cal):
    rig, cal = rig_and_cal
    assert isinstance(triangulator_for(cal), PresetTriangulator)
    with pytest.raises(TypeError):
        triangulator_for(object())
