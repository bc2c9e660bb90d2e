"""Gaussian datum (paper 000 Eq. 4-5): transmission, edges, exactness against an independent
Fourier-domain filter, the noisy paraboloid of Table 2, and clear errors."""
from __future__ import annotations


import numpy as np
import pytest

from core.errors import InputError
from core.sim.specimens import comparison_specimen, noisy_paraboloid
from core.surface.datum import ALPHA, gaussian_datum, gaussian_sigma_mm, gaussian_weights, transmission
from core.surface.heightmap import HeightMap


def test_alpha_and_sigma():
    assert ALPHA == pytest.approx(0.4697, abs=5e-5)
    assert gaussian_sigma_mm(0.8) == pytest.approx(0.1499, abs=1e-4)
    w = gaussian_weights(0.8, 0.02)
    assert w.sum() == pytest.approx(1.0)
    assert len(w) == 2 * 30 + 1          # +-0.75 lambda_c = 0.6 mm = 30 samples


@pytest.mark.parametrize("axis", [0, 1])
def test_sine_at_cutoff_keeps_half_its_amplitude(axis):
    dx = 0.02
    t = np.arange(1200) * dx
    s = np.sin(2 * np.pi * t / 0.8)
    z = np.tile(s, (300, 1)) if axis == 1 else np.tile(s[:, None], (1, 300))
    d = gaussian_datum(HeightMap(z, dx, dx))
    kept_datum = np.abs(d.datum.z_mm).max()
    kept_rough = np.abs(d.roughness.z_mm).max()
    assert kept_datum == pytest.approx(0.5, abs=0.01)
    assert kept_rough == pytest.approx(0.5, abs=0.01)
    assert transmission(0.8, dx, 0.8) == pytest.approx(0.5, abs=0.01)


def test_short_and_long_waves():
    dx = 0.02
    t = np.arange(1500) * dx
    z = np.tile(0.1 * np.sin(2 * np.pi * t / 0.1) + np.sin(2 * np.pi * t / 8.0), (200, 1))
    d = gaussian_datum(HeightMap(z, dx, dx))
    # 0.1 mm wave: all in the roughness; 8 mm wave: all in the datum (transmission > 0.99)
    r = d.roughness.z_mm[100]
    assert np.abs(r).max() == pytest.approx(0.1, rel=0.03)


def test_plane_is_reproduced_and_crop_margin():
    y, x = np.mgrid[0:200, 0:300] * 0.05
    z = 1.5 + 0.02 * x - 0.03 * y
    d = gaussian_datum(HeightMap(z, 0.05, 0.05))
    m = 12                               # 0.6 mm at 0.05 mm
    assert d.margin_px == (m, m)
    assert d.roughness.shape == (200 - 2 * m, 300 - 2 * m)
    assert np.abs(d.roughness.z_mm).max() < 1e-9
    assert d.roughness.x0_mm == pytest.approx(m * 0.05)


def test_roughness_matches_independent_fourier_filter():
    s = comparison_specimen("Ra25", size_mm=(12.0, 12.0), spacing_mm=0.02, noise_um=0.0, seed=3)
    d = gaussian_datum(s.heightmap)
    my, mx = d.margin_px
    truth = s.truth.roughness_mm[my:-my, mx:-mx]
    err = np.abs(d.roughness.z_mm - truth)
    assert err.max() < 0.01 * truth.std()


def test_reflect_edge_keeps_size():
    s = comparison_specimen("Ra25", size_mm=(6.0, 6.0), spacing_mm=0.02, noise_um=0.0, seed=1)
    d = gaussian_datum(s.heightmap, edge="reflect")
    assert d.roughness.shape == s.heightmap.shape and d.margin_px == (0, 0)


def test_noisy_paraboloid_datum_error_below_paper():
    hm, ideal = noisy_paraboloid(noise=0.2, seed=2)
    d = gaussian_datum(hm)
    my, mx = d.margin_px
    rel = np.abs(d.datum.z_mm - ideal[my:-my, mx:-mx]) / ideal[my:-my, mx:-mx]
    assert rel.max() < 0.0047      # paper Table 2: max 0.47 %
    assert (np.abs(hm.z_mm - ideal) / ideal).max() > 5 * rel.max()   # the noise was really there


def test_nan_map_is_refused_with_a_count():
    z = np.zeros((100, 100))
    z[10, 10:15] = np.nan
    with pytest.raises(InputError, match="5 missing points"):
        gaussian_datum(HeightMap(z, 0.05, 0.05), source="scan.npy")


def test_nan_policy_ignore_matches_full_map():
    s = comparison_specimen("Ra25", size_mm=(8.0, 8.0), spacing_mm=0.02, noise_um=0.0, seed=4)
    z = s.heightmap.z_mm.copy()
    full = gaussian_datum(s.heightmap).roughness.z_mm
    z[150:153, 100:300] = np.nan
    d = gaussian_datum(HeightMap(z, 0.02, 0.02), nan_policy="ignore")
    ok = np.isfinite(d.roughness.z_mm)
    assert np.count_nonzero(~ok) == 3 * 200
    err = np.abs(d.roughness.z_mm - full)
    m = d.margin_px[0]
    rows = np.arange(full.shape[0]) + m
    far = np.abs(rows - 151) > m + 2                 # beyond the kernel's reach of the gap
    assert err[far].max() < 1e-9
    assert np.nanmax(err) < 0.2 * full.std()         # near the gap the datum lacks those points


@pytest.mark.parametrize("dx, pattern", [(0.0, "positive"), (-0.1, "positive"), (float("nan"), "positive"),
                                         (0.5, "samples per")])
def test_wrong_spacing_messages(dx, pattern):
    with pytest.raises(InputError, match=pattern):
        gaussian_datum(HeightMap(np.zeros((50, 50)), dx, 0.05))


def test_map_smaller_than_cutoff():
    with pytest.raises(InputError, match="leaves nothing to evaluate"):
        gaussian_datum(HeightMap(np.zeros((20, 20)), 0.05, 0.05))
