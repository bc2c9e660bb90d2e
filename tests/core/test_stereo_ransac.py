"""Improved RANSAC of paper 002 section 6: the pre-processing model (Eq. 20-23), Eq. 27, the
pre-tested RANSAC (Eq. 24-26) for the homography, fundamental and affine models, and OpenCV's
USAC beside it - all against pairs made from the simulated rig's true projections."""
from __future__ import annotations

import numpy as np
import pytest

from core.sim.stereo_rig import default_rig
from core.stereo.ransac import (
    _required_iterations, improved_ransac, opencv_ransac, preprocess_matches, pretested_ransac,
)


def test_preprocessing_model_by_hand():
    # five displacements along slope 0.5 with lengths 10..14 px, one steep, one far too long
    p1 = np.zeros((7, 2))
    d = np.array([[8.94, 4.47], [9.84, 4.92], [10.73, 5.37], [11.63, 5.81], [12.52, 6.26],
                  [1.0, 10.0], [60.0, 30.0]])
    r = preprocess_matches(p1, p1 + d, dk=0.9, dd_px=13.0, top_fraction=0.8)
    k = d[:, 1] / d[:, 0]
    assert r.k_median == pytest.approx(np.median(k))
    lengths = np.sort(np.hypot(d[:, 0], d[:, 1]))
    assert r.d_median == pytest.approx(np.median(lengths[:6]))        # median of the shortest 80 %
    assert r.keep.tolist() == [True] * 5 + [False, False]             # slope 10 fails dk, 67 px fails dd


def test_short_displacements_pass_the_slope_test_only_with_the_guard():
    p1 = np.zeros((4, 2))
    d = np.array([[20.0, 2.0], [22.0, 2.2], [0.3, -0.9], [21.0, 2.1]])
    assert preprocess_matches(p1, p1 + d, dd_px=30).keep.tolist() == [True, True, False, True]
    assert preprocess_matches(p1, p1 + d, dd_px=30, min_len_px=2.0).keep.tolist() == [True] * 4


def test_eq27_iterations():
    # 10 % inliers, 4-point samples, 99 %: ~46,000 (FIELD_NOTES); 50 %, 8 points: 1177
    assert _required_iterations(0.10, 4, 0.99) == pytest.approx(46049, rel=1e-3)
    assert _required_iterations(0.5, 8, 0.99) == pytest.approx(np.log(0.01) / np.log(1 - 0.5**8), rel=1e-9)


@pytest.fixture(scope="module")
def pairs():
    """Pool-like 3-D points seen by the rig, 0.2 px noise, 35 % of the right points shuffled."""
    rng = np.random.default_rng(7)
    rig = default_rig()
    n = 500
    P = np.column_stack([rng.uniform(-8, 5, n), rng.uniform(-4, 4, n), rng.uniform(-1.5, 0.5, n)])
    ul, ur = rig.project(P)
    ul = ul + rng.normal(0, 0.2, ul.shape)
    ur = ur + rng.normal(0, 0.2, ur.shape)
    bad = rng.random(n) < 0.35
    ur[bad] = ur[bad][rng.permutation(int(bad.sum()))] + rng.normal(0, 5, (int(bad.sum()), 2))
    return ul, ur, ~bad


@pytest.mark.parametrize("model", ["fundamental", "affine"])
def test_pretested_ransac_separates_true_matches(pairs, model):
    ul, ur, good = pairs
    thr = 1.0 if model == "fundamental" else 2.5
    r = pretested_ransac(ul, ur, model, thr, pretest=True, max_iterations=3000, seed=1)
    recall = (r.inliers & good).sum() / good.sum()
    precision = (r.inliers & good).sum() / max(r.n_inliers, 1)
    assert recall > 0.97 and precision > 0.95, (recall, precision)
    assert r.pretest_passed < r.iterations            # the pre-test dropped models unverified


def test_pretest_verifies_fewer_models_than_traditional(pairs):
    ul, ur, good = pairs
    trad = pretested_ransac(ul, ur, "fundamental", 1.0, pretest=False, max_iterations=3000, seed=2)
    imp = pretested_ransac(ul, ur, "fundamental", 1.0, pretest=True, max_iterations=3000, seed=2)
    assert trad.pretest_passed == trad.iterations
    assert imp.pretest_passed < 0.2 * imp.iterations
    assert abs(imp.n_inliers - trad.n_inliers) <= 0.05 * trad.n_inliers


def test_homography_model_is_exact_for_a_plane_and_rejects_parallax():
    rng = np.random.default_rng(3)
    rig = default_rig()
    P = np.column_stack([rng.uniform(-6, 6, 300), rng.uniform(-4, 4, 300), np.zeros(300)])
    ul, ur = rig.project(P)
    r = pretested_ransac(ul, ur, "homography", 0.5, seed=0)
    assert r.n_inliers >= 295                       # lens distortion only bends it by < 0.5 px here
    # points 1.5 mm below the plane move by ~38 px of parallax: a homography cannot hold both
    Q = P.copy()
    Q[:150, 2] = -1.5
    ul2, ur2 = rig.project(Q)
    r2 = pretested_ransac(ul2, ur2, "homography", 1.0, seed=0)
    assert r2.n_inliers <= 160


def test_improved_ransac_uses_the_preprocessed_set(pairs):
    ul, ur, good = pairs
    r = improved_ransac(ul, ur, model="fundamental", threshold_px=1.0, dd_px=1e6, dk=1e6)
    assert r.n_q == len(ul) and r.stats["pre_kept"] == len(ul)
    r2 = improved_ransac(ul, ur, model="fundamental", threshold_px=1.0, dd_px=40.0)
    assert r2.n_q < len(ul) and not np.any(r2.inliers & ~_q(ul, ur, 40.0))


def _q(ul, ur, dd):
    return preprocess_matches(ul, ur, dd_px=dd).keep


def test_opencv_usac_beside_it(pairs):
    ul, ur, good = pairs
    r = opencv_ransac(ul, ur, "USAC_MAGSAC", "fundamental", 1.0)
    assert (r.inliers & good).sum() / good.sum() > 0.95
    assert r.model_name == "opencv:USAC_MAGSAC"


def test_too_few_pairs_give_no_model():
    r = pretested_ransac(np.zeros((5, 2)), np.ones((5, 2)), "fundamental")
    assert r.model is None and r.n_inliers == 0
