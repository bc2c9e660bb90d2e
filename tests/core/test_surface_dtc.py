"""DTC (paper 000 Eq. 6-12) against brute-force sums and the rules' intent; Tamura; grade separation."""
from __future__ import annotations

import time

import numpy as np
import pytest

from core.sim.specimens import COMPARISON_GRADES, comparison_specimen
from core.surface.dtc import deviation_ratio, dtc, energy_stack, window_means, window_pair
from core.surface.segments import segment_figures
from core.surface.tamura import tamura_coarseness


@pytest.mark.parametrize("lmax, lb", [(3, 1), (4, 2), (5, 2), (6, 3), (8, 5), (2, 1)])
def test_deviation_ratio_rule(lmax, lb):
    assert deviation_ratio(lmax) == lb


def test_window_pair():
    # Lmax 5: L_b = 2; k = 1 -> k' = 0, rho = 1; k = 5 -> k' = 3, rho = 7
    assert window_pair(1, 5) == (0, 1)
    assert window_pair(2, 5) == (0, 1)
    assert window_pair(5, 5) == (3, 7)
    assert window_pair(0, 5) == (0, 1)


def _brute_A(f, k, x, y):
    """Eq. 6 literally (x column, y row); mirrored borders as the implementation."""
    pad = 40
    fp = np.pad(f, pad, mode="reflect")
    if k == 0:
        w = fp[y - 1 + pad:y + 2 + pad, x - 1 + pad:x + 2 + pad]
        return w.mean()
    w = fp[y - 2 * k + pad:y + 2 * k + pad, x - 2 * k + pad:x + 2 * k + pad]
    assert w.shape == (4 * k, 4 * k)
    return w.sum() / (4 * k) ** 2


def test_window_means_and_energies_brute_force(rng):
    f = rng.standard_normal((60, 70))
    e = energy_stack(f, lmax=5)
    for (x, y) in [(30, 25), (12, 40), (55, 10)]:
        for k in range(6):
            assert window_means(f, k)[y, x] == pytest.approx(_brute_A(f, k, x, y), abs=1e-12)
            kp, rho = window_pair(k, 5)
            eh = abs(_brute_A(f, kp, x + rho, y) - _brute_A(f, k, x, y))
            ev = abs(_brute_A(f, kp, x, y + rho) - _brute_A(f, k, x, y))
            assert e[k, y, x] == pytest.approx(max(eh, ev), abs=1e-6)


def test_rules_and_f_crs(rng):
    # big flat squares (64 px) with weak noise: edges are boundary points (k_max = 0), the inside of
    # a square is the interior of a large primitive (k_max = Lmax)
    img = ((np.add.outer(np.arange(256) // 64, np.arange(256) // 64)) % 2).astype(float)
    img += 0.01 * rng.standard_normal(img.shape)
    r = dtc(img, lmax=5)
    assert (r.k_max[5:-5, 62:65] == 0).mean() > 0.9        # the vertical edge between x = 63 and 64
    assert (r.k_max[20:44, 20:44] == 5).mean() > 0.9       # deep inside a square
    assert np.array_equal(r.s_best, 4 * r.k_max)
    assert r.f_crs == pytest.approx(np.mean(r.s_best.astype(float) ** 2.5))
    assert r.tau_0 == pytest.approx(r.e_min_mean / 1.5) and r.t_m == pytest.approx(1.8 * r.e_min_mean)


def test_larger_primitives_give_larger_s_best(rng):
    """Paper Fig. 8: the larger the rectangle, the larger S_best inside it."""
    means = []
    for s in (3, 6, 12, 24):
        img = (np.add.outer(np.arange(240) // s, np.arange(240) // s) % 2).astype(float)
        img += 0.02 * rng.standard_normal(img.shape)
        means.append(dtc(img).s_best[20:-20, 20:-20].mean())
    assert all(b > a for a, b in zip(means[1:], means[2:])), means
    assert means[-1] > means[1]


def test_scale_and_offset_invariance(rng):
    f = rng.standard_normal((120, 130))
    a, b = dtc(f), dtc(37.0 * f + 5.0)
    assert np.array_equal(a.k_max, b.k_max)


def test_nan_pixels_left_out(rng):
    f = rng.standard_normal((80, 80))
    f[10:12, :] = np.nan
    r = dtc(f)
    assert np.isfinite(r.f_crs)


def test_tamura_best_size_grows_with_the_squares(rng):
    modes = []
    for size in (4, 8, 16):
        img = (np.add.outer(np.arange(256) // size, np.arange(256) // size) % 2).astype(float)
        img += 0.01 * rng.standard_normal(img.shape)
        t = tamura_coarseness(img)
        vals, counts = np.unique(t.s_best[32:-32, 32:-32], return_counts=True)
        modes.append(int(vals[np.argmax(counts)]))
        assert t.f_crs == pytest.approx(t.s_best.mean())
    # adjacent windows of half the square size straddle a square edge most often
    assert modes == [2, 4, 8]


def test_dtc_separates_the_four_grades_without_overlap():
    """Issue bar: no overlap of the segment values of the four simulated grades (2 specimens each)."""
    values = {}
    for g in COMPARISON_GRADES:
        v = []
        for seed in (11, 12):
            s = comparison_specimen(g.name, size_mm=(10.0, 30.0), spacing_mm=0.05, seed=seed)
            v += [f.dtc for f in segment_figures(s.heightmap, segment_mm=5.0)]
        values[g.name] = np.array(v)
        assert len(v) >= 10
    names = [g.name for g in COMPARISON_GRADES]
    for lo, hi in zip(names[:-1], names[1:]):
        assert values[lo].max() < values[hi].min(), (lo, hi, values[lo].max(), values[hi].min())


def test_speed_datum_parameters_dtc_1000_square():
    from core.surface.datum import gaussian_datum
    from core.surface.params import areal_parameters

    s = comparison_specimen("Ra25", size_mm=(20.0, 20.0), spacing_mm=0.02, seed=5)
    best = np.inf
    for _ in range(3):
        t = time.perf_counter()
        d = gaussian_datum(s.heightmap)
        areal_parameters(d.roughness)
        dtc(d.roughness.z_mm)
        best = min(best, time.perf_counter() - t)
    # bar 0.5 s on a quiet machine (bench roughness); generous here because the machine is shared
    assert best < 5.0  # guards the vectorisation only; `bench roughness` measures the bar
