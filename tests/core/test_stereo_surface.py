"""Pool surface (section 7.1): LOWESS against analytic surfaces, no surface over gaps, the pool
centre, the symmetric completion about y = y0, measures and the mesh."""
from __future__ import annotations

import numpy as np
import pytest

from core.stereo.surface import SurfaceConfig, lowess_2d, reconstruct_surface


def _bowl(x, y, yc=0.7, D=1.3, a=5.0, b=4.0):
    r2 = (x / a) ** 2 + ((y - yc) / b) ** 2
    return -D * np.clip(1 - r2, 0, None) ** 2


def _cloud(rng, n=1500, yc=0.7, noise=0.003, keep=None):
    x = rng.uniform(-5.5, 5.5, n)
    y = rng.uniform(yc - 4.5, yc + 4.5, n)
    if keep is not None:
        m = keep(x, y)
        x, y = x[m], y[m]
    return np.column_stack([x, y, _bowl(x, y, yc) + rng.normal(0, noise, len(x))])


def test_lowess_quadratic_has_no_curvature_bias_and_linear_does(rng):
    P = _cloud(rng, 3000, noise=0.0)
    q = np.column_stack([rng.uniform(-2, 2, 200), rng.uniform(-1, 2.4, 200)])
    truth = _bowl(q[:, 0], q[:, 1])
    z2 = lowess_2d(P[:, :2], P[:, 2], q, 0.2, 20, degree=2)
    z1 = lowess_2d(P[:, :2], P[:, 2], q, 0.2, 20, degree=1)
    assert np.max(np.abs(z2 - truth)) < 0.003
    assert np.mean(z1 - truth) > 0.003          # a local plane reads a concave-up bowl too high


def test_robust_lowess_ignores_spatter_and_mismatches(rng):
    P = _cloud(rng)
    out = rng.choice(len(P), 40, replace=False)
    P[out, 2] += rng.uniform(0.3, 2.0, 40)          # droplets above the surface
    S = reconstruct_surface(P, 0.035, SurfaceConfig())
    X, Y = np.meshgrid(S.x_mm, S.y_mm)
    err = np.abs(S.z_mm - _bowl(X, Y))[S.measured]
    assert np.percentile(err, 99) < 0.02
    assert np.all(S.weight[out] < 0.05)


def test_no_surface_is_invented_over_a_gap(rng):
    P = _cloud(rng, keep=lambda x, y: np.hypot(x - 2.0, y - 0.7) > 1.5)   # a 3 mm hole
    S = reconstruct_surface(P, 0.035, SurfaceConfig(symmetric_completion=False))
    assert np.isnan(S.at(2.0, 0.7))
    assert np.isfinite(S.at(-2.0, 0.7))


def test_centre_symmetry_plane_and_completion(rng):
    # only the half y > yc - 1 is seen (the far side hidden): completed from the mirror
    yc = 0.7
    P = _cloud(rng, 2500, yc=yc, keep=lambda x, y: y > yc - 1.0)
    S = reconstruct_surface(P, 0.035, SurfaceConfig())
    assert S.symmetry_y_mm == pytest.approx(yc, abs=0.05)
    assert S.centre_mm[2] == pytest.approx(-1.3, abs=0.01)
    assert S.depth_mm == pytest.approx(1.3, abs=0.01)
    assert S.completed.any()
    zc = S.at(np.array([-1.0, 1.0]), np.array([yc - 2.5, yc - 2.5]))        # completed side
    assert np.allclose(zc, _bowl(np.array([-1.0, 1.0]), np.array([yc - 2.5, yc - 2.5])), atol=0.01)
    # width and length: of the (symmetric) pool footprint covered by points (5.5 mm half-length cloud)
    assert S.width_mm == pytest.approx(9.0, abs=0.2)
    assert S.length_mm == pytest.approx(11.0, abs=0.2)


def test_mesh_is_consistent(rng):
    S = reconstruct_surface(_cloud(rng, 800), 0.035, SurfaceConfig(grid_mm=0.3))
    V, F = S.mesh()
    assert V.shape[1] == 3 and F.shape[1] == 3 and len(F) > 100
    assert F.min() >= 0 and F.max() < len(V)
    assert np.all(np.isfinite(V))


def test_too_few_points_raise():
    with pytest.raises(ValueError):
        reconstruct_surface(np.zeros((2, 3)), 0.035)


def test_lowess_uses_every_point_inside_a_wide_window(rng):
    # a window holding far more than min_points points: every point in it counts (the
    # neighbourhood search widens for those queries) - compared with a brute-force fit
    P = _cloud(rng, 4000, noise=0.01)
    q = np.column_stack([rng.uniform(-3, 3, 25), rng.uniform(-2, 3, 25)])
    window = 0.6                                         # ~45 points inside, min_points 10
    z = lowess_2d(P[:, :2], P[:, 2], q, window, 10, degree=2)
    for (qx, qy), zq in zip(q, z):
        d = np.hypot(P[:, 0] - qx, P[:, 1] - qy)
        w = np.clip(1 - (d / (window * 1.0001)) ** 3, 0, None) ** 3
        dx, dy = P[:, 0] - qx, P[:, 1] - qy
        B = np.column_stack([np.ones_like(dx), dx, dy, dx * dx, dx * dy, dy * dy])
        c = np.linalg.lstsq(B * np.sqrt(w)[:, None], P[:, 2] * np.sqrt(w), rcond=None)[0]
        assert zq == pytest.approx(c[0], abs=1e-6)
