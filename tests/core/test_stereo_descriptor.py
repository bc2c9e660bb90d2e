"""70-d descriptor (Eq. 14-18) and ratio-test matching (Eq. 19)."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from core.stereo.descriptor import colour6, descriptor70, surf64
from core.stereo.matching import match_ratio


def _texture(rng, shape=(240, 300)) -> np.ndarray:
    n = cv2.GaussianBlur(rng.standard_normal(shape).astype(np.float32), (0, 0), 2.0)
    return np.clip(128 + 60 * n / n.std(), 0, 255).astype(np.uint8)


def test_surf64_is_unit_length_and_follows_a_shift(rng):
    g = _texture(rng)
    shifted = np.roll(g, (4, 7), axis=(0, 1))
    uv = np.column_stack([rng.uniform(60, 240, 50), rng.uniform(60, 180, 50)])
    s = rng.uniform(1.2, 2.5, 50)
    d1, ok1 = surf64(g, uv, s)
    d2, ok2 = surf64(shifted, uv + [7, 4], s)
    assert d1.shape == (50, 64) and ok1.all() and ok2.all()
    assert np.allclose(np.linalg.norm(d1, axis=1), 1.0, atol=1e-5)
    assert np.max(np.abs(d1 - d2)) < 1e-5
    # different places have clearly different descriptors
    assert np.median(np.linalg.norm(d1[:25] - d1[25:], axis=1)) > 0.5


def test_surf64_marks_windows_leaving_the_image(rng):
    g = _texture(rng)
    _, ok = surf64(g, np.array([[3.0, 100.0], [150.0, 120.0]]), np.array([2.0, 2.0]))
    assert list(ok) == [False, True]


def test_colour6_is_the_mean_and_spread_of_the_3x3_neighbourhood():
    img = np.zeros((5, 5, 3), np.uint8)
    vals_r = np.array([[0, 30, 60], [90, 120, 150], [180, 210, 240]], np.uint8)
    img[1:4, 1:4, 2] = vals_r            # red channel (BGR order)
    img[1:4, 1:4, 1] = 100               # green constant
    c_std = colour6(img, np.array([[2.0, 2.0]]), "std")[0]
    c_pap = colour6(img, np.array([[2.0, 2.0]]), "paper")[0]
    var_r = float(np.var(vals_r.astype(float)))
    assert c_std[:3] == pytest.approx([120 / 255, 100 / 255, 0.0], abs=1e-6)
    assert c_std[3:] == pytest.approx([np.sqrt(var_r) / 255, 0.0, 0.0], abs=1e-6)
    assert c_pap[3] == pytest.approx(var_r / 255, rel=1e-6)       # Eq. 16 as printed


def test_descriptor70_concatenates(rng):
    g = _texture(rng)
    bgr = cv2.cvtColor(g, cv2.COLOR_GRAY2BGR)
    d, ok = descriptor70(g, bgr, np.array([[150.0, 120.0]]), np.array([1.5]), colour_weight=2.0)
    assert d.shape == (1, 70) and ok[0]
    mean = bgr[119:122, 149:152, 0].astype(float).mean() / 255.0
    assert d[0, 64:67] == pytest.approx(2.0 * np.full(3, mean), abs=1e-5)


def test_ratio_test_keeps_distinct_matches_and_drops_ambiguous_ones(rng):
    a = rng.standard_normal((40, 70)).astype(np.float32)
    b = a[::-1].copy() + 0.01 * rng.standard_normal((40, 70)).astype(np.float32)
    b[0] = b[1] + 1e-3                    # a[39] and a[38] now have two near-identical candidates
    m = match_ratio(a, b, 0.6)
    pairs = dict(zip(m.left.tolist(), m.right.tolist()))
    assert all(pairs[i] == 39 - i for i in pairs)          # every accepted match is correct
    assert 38 not in pairs and 39 not in pairs             # the ambiguous ones are rejected
    assert len(pairs) == 38
    assert len(set(m.right.tolist())) == len(m)            # one-to-one
    assert np.all(m.ratio < 0.6)
