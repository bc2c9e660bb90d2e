"""ISO 25178 parameters: analytic values and agreement with surfalize (reference only here)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from core.sim.specimens import comparison_specimen
from core.surface.datum import gaussian_datum
from core.surface.heightmap import HeightMap
from core.surface.params import areal_parameters


def test_sine_analytic():
    A = 0.01
    n = 20                                  # samples per period
    x = np.arange(40 * n)
    z = A * np.sin(2 * np.pi * x / n + 0.3)
    p = areal_parameters(HeightMap(np.tile(z, (10, 1)), 0.01, 0.01))
    sa_discrete = A * np.mean(np.abs(np.sin(2 * np.pi * np.arange(n) / n + 0.3)))
    assert p.Sa_mm == pytest.approx(sa_discrete, rel=1e-9)
    assert p.Sa_mm == pytest.approx(2 * A / np.pi, rel=0.01)
    assert p.Sq_mm == pytest.approx(A / np.sqrt(2), rel=1e-6)
    assert p.Ssk == pytest.approx(0.0, abs=1e-9)
    assert p.Sku == pytest.approx(1.5, rel=1e-6)
    assert p.Sz_mm == pytest.approx(p.Sp_mm + p.Sv_mm)


def test_gaussian_heights(rng):
    z = rng.standard_normal((400, 400)) * 0.002
    p = areal_parameters(HeightMap(z, 0.01, 0.01))
    assert p.Sa_mm / p.Sq_mm == pytest.approx(np.sqrt(2 / np.pi), rel=0.01)
    assert p.Sku == pytest.approx(3.0, abs=0.05)


def test_tilted_plane_slopes():
    y, x = np.mgrid[0:50, 0:60]
    gx, gy = 0.3, -0.4
    z = gx * x * 0.1 + gy * y * 0.1
    p = areal_parameters(HeightMap(z, 0.1, 0.1))
    assert p.Sdq == pytest.approx(np.hypot(gx, gy), rel=1e-9)
    assert p.Sdr_percent == pytest.approx((np.sqrt(1 + gx**2 + gy**2) - 1) * 100, rel=1e-9)


def test_nan_points_are_left_out(rng):
    z = rng.standard_normal((100, 100)) * 0.001
    full = areal_parameters(HeightMap(z, 0.01, 0.01))
    z2 = z.copy()
    z2[0, 0] = np.nan
    p = areal_parameters(HeightMap(z2, 0.01, 0.01))
    assert p.n_points == 9999
    assert p.Sa_mm == pytest.approx(full.Sa_mm, rel=0.01)


@pytest.mark.parametrize("grade, seed", [("Ra6.3", 1), ("Ra100", 2)])
def test_agreement_with_surfalize(grade, seed):
    from surfalize import Surface

    s = comparison_specimen(grade, size_mm=(8.0, 8.0), spacing_mm=0.02, seed=seed)
    hm = s.heightmap
    d = gaussian_datum(hm)
    mine = areal_parameters(d.roughness).as_um_dict()
    my, mx = d.margin_px
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        F = np.asarray(Surface(hm.z_mm * 1e3, 20.0, 20.0).filter("highpass", 800.0).data)[my:-my, mx:-mx]
        R = Surface(F, 20.0, 20.0)
        ref = {"Sa_um": R.Sa(), "Sq_um": R.Sq(), "Sz_um": R.Sz(), "Sp_um": R.Sp(), "Sv_um": R.Sv(), "Sku": R.Sku(),
               "Sdq": R.Sdq(), "Sdr_percent": R.Sdr(), "Ssk": R.Ssk()}
    for k, v in ref.items():
        if k == "Ssk":
            assert mine[k] == pytest.approx(v, abs=0.01 * max(1.0, abs(v)))
        else:
            assert mine[k] == pytest.approx(v, rel=0.03 if k == "Sz_um" else 0.01), k
