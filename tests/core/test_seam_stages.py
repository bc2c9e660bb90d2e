"""Each stage of the paper-003 pipeline against analytic or simulator ground truth."""
from __future__ import annotations

import numpy as np
import pytest

from core.errors import CompatibilityError, InputError
from core.seam.arc import arc_centreline, fit_parabola, improved_otsu, locate_arc_roi
from core.seam.denoise import denoise
from core.seam.deviation import DeviationFilter, FilterParams, PixelScale, PlaneScale, step_response_frames
from core.seam.model_file import SeamModel, load_model, model_to_dict, save_model
from core.seam.noise_type import identify_noise
from core.seam.seam_point import seam_point, three_point_curvature
from core.seam import seam_roi as SR
from core.sim.ktig import KtigScene


@pytest.fixture(scope="module")
def scene() -> KtigScene:
    return KtigScene(seed=11)


# ----------------------------------------------------------------------------- noise / denoise
def _plate(rng, sigma=0.0, sp=0.0):
    img = np.full((256, 256), 90.0, np.float32)
    img[:, 128:] = 140.0  # an edge
    img += rng.standard_normal(img.shape).astype(np.float32) * sigma
    out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    if sp:
        idx = rng.random(out.shape) < sp
        out[idx] = np.where(rng.random(idx.sum()) < 0.5, 0, 255)
    return out


def test_noise_type_identification(rng):
    g = identify_noise(_plate(rng, sigma=4.0))
    assert g.kind == "gaussian" and g.sigma_dn == pytest.approx(4.0, rel=0.2)
    s = identify_noise(_plate(rng, sigma=2.0, sp=0.004))
    assert s.kind == "salt_pepper" and s.kurtosis > 10
    assert identify_noise(_plate(rng)).kind == "none"


def test_noise_identification_on_simulated_frames():
    scene = KtigScene(seed=11, salt_pepper_probability=0.5)
    kinds = {}
    for i in range(80, 700, 31):
        f = scene.render(i)
        est = identify_noise(f.image, (440, 420, 400, 260))
        kinds.setdefault(f.meta["truth"]["noise"], []).append(est.kind)
    assert len(kinds.get("gaussian", [])) >= 4 and len(kinds.get("salt_pepper", [])) >= 4
    assert all(k == "gaussian" for k in kinds["gaussian"])
    assert all(k == "salt_pepper" for k in kinds["salt_pepper"])


def test_bilateral_denoises_and_keeps_the_edge(rng):
    img = _plate(rng, sigma=6.0)
    out = denoise(img, "gaussian")
    flat_in, flat_out = img[:, 20:100].std(), out[:, 20:100].std()
    assert flat_out < 0.6 * flat_in
    # edge kept: the 10-90 % rise stays within ~2 px (a Gaussian of sigma 2 would spread it)
    prof = out[100:160, 118:138].mean(axis=0)
    lo, hi = prof.min(), prof.max()
    rise = np.sum((prof > lo + 0.1 * (hi - lo)) & (prof < lo + 0.9 * (hi - lo)))
    assert rise <= 2
    sp = _plate(rng, sigma=1.0, sp=0.01)
    assert (denoise(sp, "salt_pepper")[:, 10:100] == 255).sum() == 0


# ----------------------------------------------------------------------------- arc
def _bell(u0: float, v_tip: float = 60.0, size=(300, 200)) -> np.ndarray:
    """An arc-like bell whose iso-lines are parabolas v = v_tip + k (u - u0)^2 (analytic axis u0)."""
    w, h = size
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    q = (vv - v_tip) - 0.01 * (uu - u0) ** 2  # > 0 inside the bell
    img = 40 + 200 / (1 + np.exp(-q / 3.0))
    return np.clip(img, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("u0", [140.0, 151.37, 163.8])
def test_arc_centreline_recovers_the_parabola_axis(u0):
    img = _bell(u0)
    r = arc_centreline(img, (20, 20, 260, 150))
    assert r.ok
    assert r.u_p_px == pytest.approx(u0, abs=0.1)
    t, tr = improved_otsu(img[20:170, 20:280])
    assert tr == pytest.approx(min(1.4 * t, 254.0))


def test_fit_parabola_exact():
    u = np.linspace(-50, 50, 101) + 300
    v = 10 + 0.5 * (u - 300) - 0.02 * (u - 300) ** 2
    c, rms, _ = fit_parabola(np.column_stack([u, v]))
    a0, a1, a2 = c
    assert -a1 / (2 * a2) == pytest.approx(300 + 0.5 / 0.04, abs=1e-6)
    assert rms < 1e-8


def test_arc_on_simulated_frames_against_truth(scene):
    roi = locate_arc_roi(scene.render(300).image)
    errs = []
    for i in range(150, 700, 25):
        f = scene.render(i)
        g = f.image.copy()
        x, y, w, h = roi
        g[y:y + h, x:x + w] = denoise(g[y:y + h, x:x + w], "gaussian")
        r = arc_centreline(g, roi)
        assert r.ok
        errs.append(r.u_p_px - f.meta["truth"]["arc_u_px"])
    assert np.max(np.abs(errs)) < 0.6  # px; includes the simulated arc wander (0.15 px sigma)


# ----------------------------------------------------------------------------- curvature / seam point
def test_three_point_curvature_on_circles_and_lines():
    for R in (10.0, 25.0):
        t = np.arange(0, 2 * np.pi * R) / R
        k = three_point_curvature(np.column_stack([R * np.cos(t), R * np.sin(t)]), 3)
        assert np.median(k[3:-3]) == pytest.approx(1 / R, rel=0.03)
    line = np.column_stack([np.arange(50.0), 2 * np.arange(50.0)])
    assert np.allclose(three_point_curvature(line, 3), 0)
    # a V: the maximum is at the corner
    v = np.array([(i, abs(i - 20)) for i in range(41)], float)
    assert int(np.argmax(three_point_curvature(v, 3))) == 20


def test_seam_point_against_truth(scene, rng):
    errs = []
    for i in range(120, 740, 31):
        f = scene.render(i)
        us, vs = f.meta["truth"]["seam_uv_px"]
        rx, ry = int(us - 32 + rng.integers(-8, 9)), int(vs - 40 + rng.integers(-8, 9))
        g = f.image.copy()
        g[ry - 30:ry + 160, rx - 30:rx + 100] = denoise(g[ry - 30:ry + 160, rx - 30:rx + 100], "gaussian")
        r = seam_point(g, (rx, ry, 64, 128))
        assert r.ok, r.reason
        errs.append(r.u_px - us)
        assert abs(r.tip_u_px - us) < 3.0  # the curvature maximum alone (paper's seam point), px
        assert abs(r.v_px - vs) < 6.0  # along the seam the tip is less sharp (taper)
    # refined, px; the simulated cut edges are rough (0.008 mm each), so the local gap centre
    # wanders about the nominal seam line the truth refers to
    assert np.max(np.abs(errs)) < 1.0 and np.mean(np.abs(errs)) < 0.35


def test_seam_point_refuses_a_plate_without_seam():
    scene = KtigScene(seed=3, no_seam=[(0, 1e9)])
    f = scene.render(300)
    r = seam_point(denoise(f.image, "gaussian"), (614, 470, 64, 128))
    assert not r.ok or r.quality < 0.5


# ----------------------------------------------------------------------------- windows, SVM fusion
def test_score_maps_equal_per_window_svm_scores(scene, rng):
    model = SeamModel(rng.standard_normal(3780), 0.3, rng.standard_normal(2048), -0.2)
    g = scene.render(200).image
    band, hs, ls = SR.score_windows(g, (501, 403, 230, 190), model)
    assert band[2] % 8 == 0 and band[3] % 8 == 0
    for j, i in [(0, 0), (2, 5), (hs.shape[0] - 1, hs.shape[1] - 1)]:
        x, y = band[0] + 8 * i, band[1] + 8 * j
        assert hs[j, i] == pytest.approx(SR.window_hog(g, x, y) @ model.hog_w + model.hog_b, abs=1e-3)
        assert ls[j, i] == pytest.approx(SR.window_lbp(g, x, y) @ model.lbp_w + model.lbp_b, abs=1e-4)


def test_hog_descriptor_shape_and_norm(scene):
    d = SR.window_hog(scene.render(10).image, 600, 450)
    assert d.shape == (3780,)
    blocks = d.reshape(105, 36)  # 7 x 15 blocks of 2 x 2 cells x 9 bins, L2-Hys normalised
    assert np.all(blocks >= 0)
    norms = np.linalg.norm(blocks, axis=1)
    assert np.allclose(norms[norms > 0], 1.0, atol=1e-3)
    lbp = SR.window_lbp(scene.render(10).image, 600, 450)
    assert lbp.shape == (2048,) and np.allclose(lbp.reshape(8, 256).sum(axis=1), 1.0)


def test_fusion_drops_lbp_windows_far_from_the_hog_centre():
    band = (100, 200, 400, 300)
    hs = np.full((22, 43), -1.0, np.float32)
    ls = np.full((22, 43), -1.0, np.float32)
    hs[5, 10] = hs[5, 11] = 1.0          # HOG windows at x = 180, 188; y = 240
    ls[5, 12] = 1.0                      # 24 px away: kept
    ls[5, 30] = 1.0                      # 156 px away: dropped
    r = SR.fuse_windows(band, hs, ls, max_dist_px=100)
    assert r.ok and r.lbp_dropped == 1 and len(r.lbp_windows) == 1
    assert r.roi == (188, 240, 64, 128)  # mean of x 180, 188, 196
    none = SR.fuse_windows(band, np.full((22, 43), -1.0, np.float32), ls)
    assert not none.ok


# ----------------------------------------------------------------------------- model file
def test_model_file_roundtrip_and_errors(tmp_path, rng):
    m = SeamModel(rng.standard_normal(3780), 0.5, rng.standard_normal(2048), -0.1, report={"x": 1})
    p = save_model(tmp_path / "m.json", m)
    m2 = load_model(p)
    assert np.array_equal(m.hog_w, m2.hog_w) and np.array_equal(m.lbp_w, m2.lbp_w)
    assert m2.hog_b == pytest.approx(0.5) and m2.report == {"x": 1}
    import json

    d = model_to_dict(m)
    d["schema_version"] = 99
    (tmp_path / "new.json").write_text(json.dumps(d))
    with pytest.raises(CompatibilityError, match="newer"):
        load_model(tmp_path / "new.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(InputError):
        load_model(tmp_path / "bad.json")
    with pytest.raises(InputError, match="does not exist"):
        load_model(tmp_path / "missing.json")
    # QA: an empty model said "classifies NonexNone windows"; it names what is missing now
    (tmp_path / "empty.json").write_text('{"format":"weldscope-seam-svm","schema_version":1}')
    with pytest.raises(InputError) as e:
        load_model(tmp_path / "empty.json")
    msg = str(e.value)
    assert "incomplete" in msg and "'window'" in msg and "'hog'" in msg and "'lbp'" in msg and "None" not in msg
    assert "train-seam" in msg
    for broken, what in (({**d, "schema_version": 1, "hog": {"b": 0.1}}, "damaged"),
                         ({**d, "schema_version": 1, "window": {"stride_px": 8}}, "window size"),
                         ({**d, "schema_version": "one"}, "not a number"),
                         ({**d, "schema_version": 1, "window": {"width_px": 32, "height_px": 64}}, "32 x 64")):
        (tmp_path / "b.json").write_text(json.dumps(broken))
        with pytest.raises((InputError, CompatibilityError), match=what):
            load_model(tmp_path / "b.json")
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(InputError, match="not a Weldscope seam model"):
        load_model(tmp_path / "list.json")


def test_default_model_is_shipped_with_its_report():
    m = load_model()
    rep = m.report
    assert rep["positives"] >= 900 and rep["negatives"] >= 1100
    assert rep["held_out"]["hog"]["accuracy"] > 0.9


# ----------------------------------------------------------------------------- deviation
def test_plane_scale_matches_simulator_truth(scene):
    ps = PlaneScale(scene.camera, scene.T_cam_work)
    for i in (100, 400, 700):
        t = scene.render(i).meta["truth"]
        us, vs = t["seam_uv_px"]
        assert ps.lateral_mm(us, vs, t["arc_u_px"]) == pytest.approx(t["deviation_mm"], abs=0.002)
        assert ps.mm_per_px_at(us, vs) == pytest.approx(t["mm_per_px"], rel=0.01)
    assert PixelScale(0.023).lateral_mm(110, 0, 100) == pytest.approx(0.23)


def test_filter_rejects_outliers_and_reacquires_a_real_step():
    f = DeviationFilter(FilterParams())
    outs = [f.update(k * 0.01, 0.5 + 0.001 * k) for k in range(10)]
    assert not outs[0].valid and all(o.valid for o in outs[1:])  # the first value is only confirmed by the second
    spike = f.update(0.10, 1.2)
    assert not spike.accepted and not spike.valid and "outlier" in spike.reason
    ok = f.update(0.11, 0.511)
    assert ok.valid and ok.value_mm == pytest.approx(0.511, abs=0.01)
    # the seam really moved by 0.4 mm: held for reacquire_frames - 1 frames, then followed
    res = [f.update(0.12 + 0.01 * k, 0.91) for k in range(4)]
    assert [r.valid for r in res][:2] == [False, False] and res[2].valid and res[3].valid
    assert res[3].value_mm == pytest.approx(0.91, abs=0.02)


def test_filter_has_no_lag_on_a_ramp_and_its_step_latency_is_as_documented():
    f = DeviationFilter(FilterParams())
    out = None
    for k in range(60):
        out = f.update(k / 100, 0.004 * k)  # 0.4 mm/s drift
    assert out.value_mm == pytest.approx(0.004 * 59, abs=1e-4)
    assert step_response_frames(FilterParams()) == 2          # docs/seam-tracking.md
    assert step_response_frames(FilterParams(mode="none")) == 0


def test_the_per_frame_pipeline_makes_no_lapack_call(monkeypatch, scene):
    """Speed on a loaded machine: np.linalg.lstsq (LAPACK/BLAS) woke OpenBLAS's worker threads on
    every frame, which then spun: 3.5 ms of extra CPU and ~5 ms of wall time per frame on the
    2-core box (process CPU 7.8 ms against 4.3 ms of the pipeline thread). The per-frame path
    solves its 2- and 3-unknown fits in closed form; here any LAPACK least-squares call fails."""
    from core.seam.pipeline import SeamPipeline

    pipe = SeamPipeline(load_model())
    frames = [scene.render(i) for i in (400, 401, 402)]
    pipe.process(frames[0])

    def forbidden(*a, **k):
        raise AssertionError("LAPACK least squares in the per-frame path")

    monkeypatch.setattr(np.linalg, "lstsq", forbidden)
    monkeypatch.setattr(np, "polyfit", forbidden)
    rs = [pipe.process(f) for f in frames[1:]]
    assert all(r.valid for r in rs)
    for r, f in zip(rs, frames[1:]):
        assert abs(r.raw_deviation_mm - f.meta["truth"]["deviation_mm"]) < 0.05


def test_a_pipeline_puts_opencvs_own_blas_on_one_thread():
    """OpenCV's bundled OpenBLAS (cv2.gemm: the window scores) spun its idle worker after every
    call: whole-process CPU 11.3 ms per tracked frame at 100 frames/s against 5.0 ms on one
    thread (bench link, 2-core box). A pipeline sets it to one thread for the process."""
    pytest.importorskip("threadpoolctl")
    from core.seam.blas import cv_blas_threads
    from core.seam.pipeline import SeamPipeline

    SeamPipeline(load_model())
    assert cv_blas_threads() == 1
