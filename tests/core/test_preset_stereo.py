"""Preset dot-matrix stereo lookup (paper 002 Eq. 1-5) against the simulator's exact geometry.

These tests build the lookup from exact dot projections (plus centroid-like noise), so they are
fast; tests/core/test_preset_stereo_images.py runs the full chain from rendered images.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from bench._util import best_time
from calibration_targets.dot_matrix import default_target
from core.calib.classical_stereo import ClassicalStereoCalibration, calibrate_classical_stereo
from core.calib.dots import PlaneDots
from core.calib.preset_stereo import (PresetStereoCalibration, error_summary, relative_distance_errors,
                                      validate_leave_one_plane_out)
from core.errors import CalibrationError, CompatibilityError, InputError
from core.sim.dot_planes import DotPlanesScene
from core.sim.stereo_rig import default_rig

YS = np.arange(-10.0, 10.001, 0.5)


def exact_planes(rig, ys=YS, noise_px=0.03, seed=0, drop=None):
    """Indexed dots of every plane from the rig's exact projection (+ Gaussian centroid noise)."""
    t = default_target()
    rng = np.random.default_rng(seed)
    L, R = [], []
    for k, y in enumerate(ys):
        w = t.world_points(y)
        for uv, out in zip(rig.project(w), (L, R)):
            m = (uv[:, 0] >= 4) & (uv[:, 0] <= 595) & (uv[:, 1] >= 4) & (uv[:, 1] <= 495)
            if drop is not None:
                m &= ~drop(k, t.indices())
            out.append(PlaneDots(t.indices()[m], uv[m] + rng.normal(0, noise_px, (m.sum(), 2))))
    return L, R


@pytest.fixture(scope="module")
def rig():
    return default_rig()


@pytest.fixture(scope="module")
def cal(rig):
    L, R = exact_planes(rig)
    return PresetStereoCalibration.from_planes(YS, L, R, 1.0, (600, 500))


@pytest.fixture(scope="module")
def validation(rig):
    return DotPlanesScene(rig=rig).validation_points(3000, seed=5)


def test_bars_on_validation_points(cal, validation):
    xyz, ul, ur = validation
    r = cal.triangulate_ex(ul, ur)
    assert r.valid.mean() > 0.99
    s = error_summary(r.xyz, xyz)
    assert s["max_relative_error_pct"] < 0.6          # paper's bar
    assert s["mean_abs_error_mm"] <= 0.02             # issue's bar
    assert s["max_abs_error_mm"] < 0.05
    # reconstructed y really interpolates between planes (not snapped to the nearest plane)
    assert np.abs(r.xyz[r.valid, 1] - xyz[r.valid, 1]).mean() < 0.01
    assert np.all((r.lam[r.valid] > -0.6) & (r.lam[r.valid] < 1.6))


def test_exact_on_a_calibrated_dot(cal, rig):
    t = default_target()
    w = t.world_points(2.5, np.array([[3, -4], [-5, 6], [0, 0]]))
    ul, ur = rig.project(w)
    xyz = cal.triangulate(ul, ur)
    assert np.abs(xyz - w).max() < 0.01


def test_window_search_equals_all_planes(cal, validation, rng):
    xyz, ul, ur = validation
    ur_bad = ur + rng.normal(0, 2.0, ur.shape)  # mismatched pairs too
    for a, b in ((ul, ur), (ul, ur_bad)):
        w = cal.triangulate_ex(a, b)
        f = cal.triangulate_ex(a, b, search="all")
        np.testing.assert_array_equal(w.valid, f.valid)
        np.testing.assert_array_equal(w.plane_lo, f.plane_lo)
        np.testing.assert_allclose(w.xyz, f.xyz, equal_nan=True)


def test_speed_10000_pairs(cal, rig):
    xyz, ul, ur = DotPlanesScene(rig=rig).validation_points(10000, seed=9)
    t = best_time(lambda: cal.triangulate(ul, ur), 3)
    # The 0.5 s bar is measured by `bench stereo-calib`; this guards the vectorisation only.
    assert t <= 3.0, f"10,000 pairs took {t:.3f} s"


def test_residual_flags_mismatches(cal, validation):
    xyz, ul, ur = validation
    good = cal.triangulate_ex(ul[:200], ur[:200])
    bad = cal.triangulate_ex(ul[:200], ur[:200] + np.array([0.0, 6.0]))  # 6 px off the epipolar line
    assert np.nanmedian(good.residual_mm) < 0.005
    assert np.nanmedian(bad.residual_mm) > 0.1


def test_outside_volume_is_nan(cal, rig):
    w = np.array([[0.0, 14.0, 0.0], [0.0, -13.0, 0.0], [0.0, 0.0, 0.0]])
    ul, ur = rig.project(w)
    r = cal.triangulate_ex(ul, ur)
    assert list(r.valid) == [False, False, True]
    assert np.isnan(r.xyz[:2]).all()
    xyz = cal.triangulate(np.array([[-50.0, 10.0]]), np.array([[700.0, 10.0]]))  # off the images
    assert np.isnan(xyz).all()


def test_eq1_is_the_affine_least_squares_of_the_four_nearest_dots(cal):
    """Eq. 1 at a pixel, recomputed independently with numpy's lstsq on the 4 nearest dots."""
    p = 17
    g = cal.grid_left[p]
    ib, ia = np.nonzero(np.isfinite(g[..., 0]))
    pix = g[ib, ia]
    wld = np.column_stack([(ia + cal.a_min) * cal.pitch_mm, (ib + cal.b_min) * cal.pitch_mm])
    rng = np.random.default_rng(3)
    q = pix[rng.choice(len(pix), 20)] + rng.uniform(-10, 10, (20, 2))
    got = cal.map_to_planes(q, "left")[:, p]
    for k in range(len(q)):
        near = np.argsort(np.linalg.norm(pix - q[k], axis=1))[:4]
        A = np.column_stack([pix[near], np.ones(4)])
        M, *_ = np.linalg.lstsq(A, wld[near], rcond=None)
        expect = np.append(q[k], 1.0) @ M
        np.testing.assert_allclose(got[k], expect, atol=1e-9)


def test_paper_literal_interpolation_finds_the_same_y(cal, validation):
    xyz, ul, ur = validation
    v = cal.triangulate_ex(ul, ur)
    p = cal.triangulate_ex(ul, ur, interpolation="paper")
    ok = v.valid & p.valid
    # Eq. 4 (the zero crossing of the disparity component) gives y as well as the vector form;
    # Eq. 3/5 (x from plane p1 only, z mixed across planes) are coarser on this oblique rig.
    assert np.abs(p.xyz[ok, 1] - xyz[ok, 1]).mean() < 0.01
    assert np.abs(p.xyz[ok] - xyz[ok]).mean() > np.abs(v.xyz[ok] - xyz[ok]).mean()


def test_save_load_roundtrip(cal, validation, tmp_path):
    xyz, ul, ur = validation
    path = cal.save(tmp_path / "preset.json")
    d = json.loads(path.read_text())
    assert d["schema_version"] == 1 and d["kind"] == "preset_stereo"
    assert d["planes_y_mm"][0] == -10.0 and len(d["planes_y_mm"]) == 41
    back = PresetStereoCalibration.load(path)
    np.testing.assert_allclose(back.triangulate(ul, ur), cal.triangulate(ul, ur), atol=2e-4, equal_nan=True)


def test_load_errors(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        PresetStereoCalibration.load(tmp_path / "nope.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(InputError, match="cannot be read"):
        PresetStereoCalibration.load(tmp_path / "bad.json")
    (tmp_path / "v9.json").write_text(json.dumps({"kind": "preset_stereo", "schema_version": 9}))
    with pytest.raises(CompatibilityError, match="schema_version 9"):
        PresetStereoCalibration.load(tmp_path / "v9.json")
    (tmp_path / "other.json").write_text(json.dumps({"kind": "camera", "schema_version": 1}))
    with pytest.raises(CompatibilityError, match="not a preset stereo"):
        PresetStereoCalibration.load(tmp_path / "other.json")


def test_unequal_inputs_are_refused(rig):
    L, R = exact_planes(rig, ys=YS[:3])
    with pytest.raises(InputError, match="2 left and 3 right"):
        PresetStereoCalibration.from_planes(YS[:3], L[:2], R)
    with pytest.raises(InputError, match="pairs"):
        PresetStereoCalibration.from_planes(YS[:3], L, R).triangulate(np.zeros((3, 2)), np.zeros((2, 2)))


def test_half_occluded_plane_is_used_where_it_has_dots(rig, validation):
    """Plane 20 (y = 0) keeps only a <= 0 dots in both cameras: points there still reconstruct."""
    L, R = exact_planes(rig, drop=lambda k, ab: (k == 20) & (ab[:, 0] > 0))
    cal = PresetStereoCalibration.from_planes(YS, L, R)
    xyz, ul, ur = validation
    r = cal.triangulate_ex(ul, ur)
    assert r.valid.mean() > 0.99
    s = error_summary(r.xyz, xyz)
    assert s["mean_abs_error_mm"] <= 0.02 and s["max_relative_error_pct"] < 0.6


def test_missing_planes_are_bridged(rig, validation):
    keep = [i for i in range(len(YS)) if i not in (10, 11)]
    L, R = exact_planes(rig)
    cal = PresetStereoCalibration.from_planes(YS[keep], [L[i] for i in keep], [R[i] for i in keep])
    xyz, ul, ur = validation
    s = error_summary(cal.triangulate(ul, ur), xyz)
    assert s["mean_abs_error_mm"] <= 0.02


def test_leave_one_plane_out_validation(cal):
    v = validate_leave_one_plane_out(cal, planes=[5, 20, 35])
    assert v["n_reconstructed"] > 500
    assert v["mean_abs_error_mm"] < 0.02 and v["max_relative_error_pct"] < 0.6


def test_relative_error_definition():
    t = np.array([[0, 0, 0], [10, 0, 0], [0, 0, 20.0]])
    e = t.copy()
    e[1, 0] = 10.05  # the 10 mm length is 0.5 % long
    rel = relative_distance_errors(e, t, 5.0)
    assert rel.max() == pytest.approx(0.005, rel=1e-6)


def test_classical_comparison(rig, validation, tmp_path):
    L, R = exact_planes(rig)
    cl = calibrate_classical_stereo(YS, L, R, 1.0, (600, 500))
    assert cl.rms_px["stereo"] < 0.1
    np.testing.assert_allclose(cl.left.K, rig.left.K, rtol=2e-3, atol=2.0)
    xyz, ul, ur = validation
    s = error_summary(cl.triangulate(ul, ur), xyz)
    assert s["mean_abs_error_mm"] < 0.005
    back = ClassicalStereoCalibration.load(cl.save(tmp_path / "c.json"))
    np.testing.assert_allclose(back.triangulate(ul[:50], ur[:50]), cl.triangulate(ul[:50], ur[:50]), atol=1e-9)


def test_classical_needs_several_planes(rig):
    L, R = exact_planes(rig, ys=YS[:1])
    with pytest.raises(CalibrationError, match="one plane"):
        calibrate_classical_stereo(YS[:1], L, R, 1.0, (600, 500))


def test_prism_lens_preset_unaffected(validation):
    """With distortion outside the 5-coefficient model the lookup stays at its accuracy."""
    rig = default_rig(lens="prism")
    L, R = exact_planes(rig)
    cal = PresetStereoCalibration.from_planes(YS, L, R)
    xyz, ul, ur = DotPlanesScene(rig=rig).validation_points(1500, seed=5)
    s = error_summary(cal.triangulate(ul, ur), xyz)
    assert s["mean_abs_error_mm"] <= 0.02 and s["max_relative_error_pct"] < 0.6


def test_rig_ground_truth_api(rig):
    w = np.array([[1.0, -3.0, 2.0], [-4.0, 6.0, -5.0]])
    ul, ur = rig.project(w)
    assert ul.shape == ur.shape == (2, 2)
    np.testing.assert_allclose(rig.triangulate_ideal(ul, ur), w, atol=1e-6)
    assert rig.left.size == rig.right.size == (600, 500)
    # world frame: +x is image-left, +z is image-up, +y towards the cameras
    u0, _ = rig.project(np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1]]))
    assert u0[1, 0] < u0[0, 0] and u0[2, 1] < u0[0, 1]
    zl, _ = rig.depth(np.array([[0, 5.0, 0], [0, -5.0, 0]]))
    assert zl[0] < zl[1]


def test_pairs_csv_errors_name_the_file_line(tmp_path):
    """Our own message with the 1-based line of the file (comments and blank lines counted), never numpy's."""
    from app.commands.stereo_triangulate import read_pairs

    p = tmp_path / "pairs.csv"
    cases = {
        "u1,v1,u2,v2\n100,200,nan,300\n1,2,3\nabc,1,2,3\n": "line 3: 3 value(s) where the header has 4 columns",
        "u1,v1,u2,v2\n100,200,,300\n300,250,310,260\n": "line 2: u2 is empty",
        "# comment\n\n1,2,3,4\n1,2,abc,4\n": "line 4: u2 is 'abc', not a number",
        "1,2,3,4\n1,2,3,4,5\n": "line 2: 5 value(s) where 4 are expected",
        "u1,v1,u2,v2\n1,inf,3,4\n": "line 2: v1 is infinite",
        "\na,b\n1,2\n": "line 2: the header must name the columns u1,v1,u2,v2",
    }
    for text, expected in cases.items():
        p.write_text(text)
        with pytest.raises(InputError) as ei:
            read_pairs(p)
        msg = str(ei.value)
        assert msg.startswith(f"{p}, {expected}"), msg
        assert "usecols" not in msg and "row 0" not in msg and "float64" not in msg
    # columns by name in any order, extra columns ignored; nan passes through (one output row per pair)
    p.write_text("v2,u2,id,v1,u1\n4,3,x,2,1\n8,nan,y,6,5\n")
    np.testing.assert_array_equal(read_pairs(p), [[1, 2, 3, 4], [5, 6, np.nan, 8]])
