"""The simulated weld pool (scene "pool"): a stereo colour pair with ground truth that is
consistent with the surface function and the rig."""
from __future__ import annotations

import numpy as np
import pytest

from core.sim.scenes import available_scenes, make_scene
from core.sim.weld_pool import WeldPoolScene


@pytest.fixture(scope="module")
def scene_and_frame():
    sc = WeldPoolScene(seed=5, supersample=1)
    return sc, sc.render(12)


def test_scene_is_registered():
    assert "pool" in available_scenes()
    assert make_scene("pool", seed=1, supersample=1).name == "pool"


def test_frame_is_a_synchronised_colour_pair_with_truth(scene_and_frame):
    sc, f = scene_and_frame
    assert f.is_stereo and f.image.shape == (500, 600, 3) and f.right.shape == f.image.shape
    assert f.image.dtype == np.uint8
    t = f.meta["truth"]
    for k in ("width_mm", "length_mm", "depth_mm", "centre_mm", "tracers_mm", "spatter_mm", "symmetry_y_mm"):
        assert k in t
    assert f.t_s == pytest.approx(12 / sc.nominal_fps)
    # the pool glows: its pixels are far brighter than the plate around it
    uv_l, _ = sc.rig.project(np.array([t["centre_mm"]]))
    u, v = np.rint(uv_l[0]).astype(int)
    assert f.image[v - 20:v + 20, u - 20:u + 20].mean() > 2.5 * f.image[5:60, 5:60].mean()


def test_truth_is_consistent_with_the_surface(scene_and_frame):
    sc, f = scene_and_frame
    t = f.meta["truth"]
    T = np.asarray(t["tracers_mm"])
    assert len(T) == 3
    assert np.allclose(T[:, 2], sc.height(T[:, 0], T[:, 1], 12))           # tracers float on the surface
    assert np.all(T[:, 2] < -0.7)                                           # deep, like the paper's (~-1.3 mm)
    assert sc.rig.in_view(T, 10).all()
    # the lowest point is the minimum of the surface, depth = -z0 (plate at z = 0)
    c = np.asarray(t["centre_mm"])
    xs, ys = np.meshgrid(np.linspace(-8, 6, 141), np.linspace(-4.5, 4.5, 91))
    assert sc.height(xs, ys, 12).min() >= c[2] - 1e-3
    assert t["depth_mm"] == pytest.approx(-c[2])
    # symmetric about y = y_c (the basis of the symmetric completion)
    yc = t["symmetry_y_mm"]
    d = np.linspace(0.1, 4.0, 30)
    assert np.allclose(sc.height(-1.0, yc + d, 12), sc.height(-1.0, yc - d, 12))
    # spatter flies above the surface
    S = np.asarray(t["spatter_mm"])
    assert np.all(S[:, 2] > sc.height(S[:, 0], S[:, 1], 12))


def test_pool_varies_over_the_weld():
    sc = WeldPoolScene(seed=5)
    w = [sc.truth(i)["width_mm"] for i in (0, 60, 120, 180)]
    d = [sc.truth(i)["depth_mm"] for i in (0, 60, 120, 180)]
    assert np.ptp(w) > 0.1 and np.ptp(d) > 0.02
