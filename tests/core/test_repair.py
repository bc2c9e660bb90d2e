"""Repair of lost stripe data (paper 001) on simulated lap welds, against the simulator's truth."""
from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from core.laser.repair import (LOST, MEASURED, REPAIRED, RepairGeometry, fit_lap_weld_model, lost_segments,
                               repair_profile, repair_profile_mmo, repair_scan)
from core.sim.specimens import lap_weld_scan, lap_weld_section, reflected_intensity


def test_lost_segments():
    m = np.array([0, 1, 1, 0, 0, 1, 0, 1, 1, 1], bool)
    assert lost_segments(m) == [(1, 3), (5, 6), (7, 10)]
    assert lost_segments(np.zeros(4, bool)) == []


def test_model_feature_points_on_a_clean_profile():
    sc = lap_weld_scan(n_profiles=5, loss_target=0.0, speckle_share=0.0, defect_rate=0.0, seed=4)
    for p in range(5):
        m = fit_lap_weld_model(sc.x_mm, sc.truth.z_mm[p])
        assert m is not None and m.upper_side == "left"
        assert m.xa == pytest.approx(sc.truth.a_x_mm[p], abs=0.25)
        assert m.xb == pytest.approx(sc.truth.b_x_mm[p], abs=0.35)
        assert m.c[0] == pytest.approx(sc.truth.c_x_mm[p], abs=0.3)
        assert m.c[1] == pytest.approx(sc.truth.z_mm[p].max(), abs=0.05)


@pytest.fixture(scope="module", params=[0.2, 0.4])
def weld(request):
    return lap_weld_scan(n_profiles=120, loss_target=request.param, seed=500 + int(10 * request.param))


def test_repair_bar_on_simulated_lap_welds(weld):
    sc = weld
    lost_share = np.mean(~np.isfinite(sc.z_mm))
    assert 0.18 < lost_share < 0.42
    r = repair_scan(sc.x_mm, sc.z_mm, sc.intensity, usable=~sc.saturated,
                    geometry=RepairGeometry(**dataclasses.asdict(sc.geometry)))
    rep = r.status == REPAIRED
    err = np.abs(r.z_mm - sc.truth.z_mm)[rep]
    assert r.proportion >= 0.64
    assert err.mean() <= 0.2
    m = repair_scan(sc.x_mm, sc.z_mm, method="mmo")
    assert m.proportion < 0.5 * r.proportion     # the baseline only closes short gaps


def test_status_flags(weld):
    sc = weld
    r = repair_scan(sc.x_mm, sc.z_mm, sc.intensity, usable=~sc.saturated)
    meas = np.isfinite(sc.z_mm)
    assert np.array_equal(r.status == MEASURED, meas)
    assert np.array_equal(r.z_mm[meas], sc.z_mm[meas])           # measured points untouched
    assert np.all(np.isfinite(r.z_mm[r.status == REPAIRED]))
    assert np.all(np.isnan(r.z_mm[r.status == LOST]))
    assert np.all(r.reason[r.status == LOST] > 0)
    assert np.all(r.status[sc.saturated] != REPAIRED)             # no intensity, no repair


def test_intensity_recovers_a_defect_the_model_cannot():
    """A 0.3 mm bump on the flank hidden in a lost segment: the arc model misses it, the intensity
    finds it. (A defect that reverses the slope near the crown cannot be told from intensity
    alone: cos(theta) is even, the model sets the sign; see docs/surface.md.)"""
    x = np.arange(-10, 10.0001, 0.05)
    z, _ = lap_weld_section(x, 3.0, -2.5, 3.5, 4.0)
    bump = 0.3 * np.exp(-0.5 * ((x - 2.0) / 0.5) ** 2)
    z = z + bump
    geo = RepairGeometry()
    diff, spec = reflected_intensity(x, z, np.gradient(z, x), np.zeros_like(z), geo, specular=0.0)
    lost = (x > 0.5) & (x < 3.0)
    zin = np.where(lost, np.nan, z)
    r = repair_profile(x, zin, diff, geometry=geo)
    rep = r.status == REPAIRED
    assert rep.sum() >= 0.9 * lost.sum()
    err = np.abs(r.z_mm - z)[rep]
    zm, _ = r.model.z_and_slope(x)
    model_err = np.abs(zm - z)[rep]
    assert err.max() < 0.05
    assert model_err.max() > 0.2
    assert err.mean() < 0.3 * model_err.mean()


def test_mmo_closes_short_gaps_only():
    x = np.arange(100) * 0.1
    z = 0.5 * x
    zin = z.copy()
    zin[10:13] = np.nan            # 3 points: closed
    zin[40:60] = np.nan            # 20 points: stays lost
    r = repair_profile_mmo(x, zin, element_px=7)
    assert np.all(r.status[10:13] == REPAIRED)
    np.testing.assert_allclose(r.z_mm[10:13], z[10:13])
    assert np.all(r.status[40:60] == LOST) and np.all(np.isnan(r.z_mm[40:60]))


def test_profile_without_model_is_left_lost():
    x = np.arange(200) * 0.05
    z = np.full(200, np.nan)
    z[:15] = 0.0
    r = repair_profile(x, z, np.ones(200))
    assert r.model is None and r.n_repaired == 0 and "model" in r.message


def test_speed_per_profile():
    sc = lap_weld_scan(n_profiles=60, loss_target=0.3, seed=9)
    geo = RepairGeometry(**dataclasses.asdict(sc.geometry))
    best = np.inf
    for _ in range(3):
        t = time.perf_counter()
        for p in range(60):
            repair_profile(sc.x_mm, sc.z_mm[p], sc.intensity[p], usable=~sc.saturated[p], geometry=geo)
        best = min(best, (time.perf_counter() - t) / 60)
    # The 1 ms bar is measured by `bench repair`; this only guards against losing the
    # vectorisation (a per-point Python loop would be ~100x slower), with room for a loaded machine.
    assert best < 1e-2
