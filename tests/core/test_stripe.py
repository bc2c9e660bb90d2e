"""Stripe centre detector against analytic stripes with exact centres (core.sim.laser_scenes)."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from core.laser.stripe import (FLAG_DOUBLED, FLAG_EDGE, FLAG_SATURATED, FLAG_WEAK, StripeParams, centroid_columns,
                               extract_stripe, intensity_image, per_column, steger_full_image)
from core.sim.laser_scenes import synthetic_stripe


def _score(points, st):
    vc = per_column(points, st.image.shape[1])
    vis = np.isfinite(st.v_true)
    err = vc - st.v_true
    rms = float(np.sqrt(np.nanmean(err[vis] ** 2)))
    coverage = float(np.mean(np.isfinite(vc[vis])))
    false = int(np.sum(np.isfinite(vc) & ~vis) + np.sum(np.abs(err[vis]) > 1.0))
    return rms, coverage, false


@pytest.mark.parametrize("sigma", [1.5, 3.0])
def test_centre_rms_coverage_false_points(sigma):
    rng = np.random.default_rng(11)
    st = synthetic_stripe(width=800, height=400, rng=rng, sigma_px=sigma, read_noise_dn=3.0, speckle=0.05,
                          amplitude_dn=200.0, gaps=((100, 160),))
    rms, cov, false = _score(extract_stripe(st.image), st)
    assert rms <= 0.03, rms
    assert cov >= 0.99
    assert false == 0


def test_no_sub_pixel_phase_bias():
    # a clean line sweeping through every sub-pixel phase: the Newton correction removes the bias
    rng = np.random.default_rng(0)
    st = synthetic_stripe(width=400, height=200, rng=rng, sigma_px=2.0, read_noise_dn=0, full_well_e=0, speckle=0,
                          amplitude_dn=200.0, centre=lambda u: 100.0 + u / 400)
    err = per_column(extract_stripe(st.image), 400) - st.v_true
    phase = st.v_true % 1
    for lo in np.arange(0, 1, 0.125):
        sel = (phase >= lo) & (phase < lo + 0.125)
        assert abs(np.nanmean(err[sel])) < 0.005, (lo, np.nanmean(err[sel]))


def test_beats_plain_baselines_on_the_same_image():
    rng = np.random.default_rng(5)
    st = synthetic_stripe(width=640, height=320, rng=rng, sigma_px=2.0, read_noise_dn=2.5, speckle=0.1, amplitude_dn=200.0)
    ours = _score(extract_stripe(st.image), st)[0]
    cen = _score(centroid_columns(st.image), st)[0]
    full = _score(steger_full_image(st.image), st)[0]
    assert ours < 0.5 * cen and ours < full


def test_no_stripe_gives_no_points():
    rng = np.random.default_rng(2)
    for _ in range(3):
        img = synthetic_stripe(width=640, height=480, rng=rng, amplitude_dn=0.0, read_noise_dn=3.0).image
        assert len(extract_stripe(img)) == 0


def test_weak_and_saturated_flags():
    rng = np.random.default_rng(3)
    weak = synthetic_stripe(width=640, height=300, rng=rng, sigma_px=2.0, read_noise_dn=2.0, speckle=0.05, amplitude_dn=18.0)
    pw = extract_stripe(weak.image)
    assert len(pw) > 0.9 * 640 and np.mean((pw.flags & FLAG_WEAK) > 0) > 0.9
    sat = synthetic_stripe(width=640, height=300, rng=rng, sigma_px=2.0, read_noise_dn=2.0, speckle=0.05, amplitude_dn=450.0)
    ps = extract_stripe(sat.image)
    assert np.mean((ps.flags & FLAG_SATURATED) > 0) > 0.95
    assert _score(ps, sat)[0] < 0.05  # a clipped symmetric stripe still has its centre
    bright = synthetic_stripe(width=640, height=300, rng=rng, sigma_px=2.0, read_noise_dn=2.0, speckle=0.05, amplitude_dn=150.0)
    assert np.count_nonzero(extract_stripe(bright.image).flags) == 0


def test_doubled_reflection_is_flagged_and_all_points_returns_both():
    rng = np.random.default_rng(4)
    st = synthetic_stripe(width=800, height=400, rng=rng, sigma_px=2.0, read_noise_dn=2.5, speckle=0.05,
                          amplitude_dn=200.0, reflection=(60.0, 0.5, 300, 500), centre=lambda u: 150.0 + 0.03 * u)
    p = extract_stripe(st.image)
    col = np.rint(p.u).astype(int)
    dbl = (p.flags & FLAG_DOUBLED) > 0
    inside = (col >= 300) & (col < 500)
    assert dbl[inside].mean() > 0.95 and dbl[~inside].mean() < 0.01
    assert _score(p, st)[0] < 0.03  # the stronger (true) line is the one kept
    pa = extract_stripe(st.image, StripeParams(all_points=True))
    refl = np.abs(pa.v - np.interp(pa.u, np.arange(800), np.nan_to_num(st.reflection_v, nan=-1e6))) < 0.3
    assert np.unique(np.rint(pa.u[refl])).size > 190


def test_vertical_orientation_matches_transposed_and_auto_picks_it():
    rng = np.random.default_rng(6)
    st = synthetic_stripe(width=600, height=300, rng=rng, sigma_px=2.0, read_noise_dn=2.5, speckle=0.05, amplitude_dn=200.0)
    img_t = np.ascontiguousarray(st.image.T)  # the line now runs down the image
    for orient in ("vertical", "auto"):
        p = extract_stripe(img_t, StripeParams(orientation=orient))
        assert p.orientation == "vertical"
        # u of the transposed image is v of the original
        row = np.rint(p.v).astype(int)
        err = p.u - st.v_true[row]
        assert np.sqrt(np.nanmean(err**2)) < 0.03 and len(p) >= 0.99 * 600


def test_green_line_on_a_chessboard_colour_image():
    rng = np.random.default_rng(7)
    st = synthetic_stripe(width=640, height=480, rng=rng, sigma_px=2.0, read_noise_dn=1.0, speckle=0.05,
                          amplitude_dn=120.0, background_dn=0.0, centre=lambda u: 200.0 + 0.1 * u)
    yy, xx = np.mgrid[0:480, 0:640]
    board = np.where(((xx // 40) + (yy // 40)) % 2 == 0, 40.0, 190.0)
    bgr = np.stack([board, board, board], axis=2)
    bgr[..., 1] += st.image.astype(float)
    bgr = np.clip(bgr, 0, 255).astype(np.uint8)
    img, name = intensity_image(bgr, "auto")
    assert name == "green excess"
    p = extract_stripe(bgr, StripeParams(orientation="auto"))
    assert p.channel == "green excess" and p.orientation == "horizontal"
    # grey analysis of the same image would see the squares; the excess does not
    vc = per_column(p, 640)
    err = vc - st.v_true
    far = np.abs((np.arange(640) % 40) - 20) < 16  # away from the square edges crossing the line
    assert np.sqrt(np.nanmean(err[far] ** 2)) < 0.05 and np.mean(np.isfinite(vc)) > 0.97


def test_mask_limits_the_search():
    rng = np.random.default_rng(8)
    st = synthetic_stripe(width=640, height=300, rng=rng, sigma_px=2.0, read_noise_dn=2.0, speckle=0.05, amplitude_dn=200.0)
    mask = np.zeros(st.image.shape, bool)
    mask[:, 200:400] = True
    p = extract_stripe(st.image, mask=mask)
    assert len(p) > 190 and p.u.min() >= 199.5 and p.u.max() <= 399.5


def test_16_bit_and_width_estimate():
    rng = np.random.default_rng(9)
    st = synthetic_stripe(width=640, height=300, rng=rng, sigma_px=2.5, read_noise_dn=1.0, speckle=0.0, amplitude_dn=200.0,
                          centre=lambda u: 150.3 + 0 * u)
    img12 = (st.image.astype(np.uint16) * 16)  # 12-bit data in uint16
    p = extract_stripe(img12)
    rms, cov, false = _score(p, st)
    # thresholds scale with the detected bit depth (12 bit), not the uint16 range: full coverage
    assert rms < 0.03 and cov >= 0.99 and false == 0, (rms, cov)
    assert abs(np.median(p.width_px) - 2.5) < 0.25
    assert cv2.imencode(".png", img12)[0]  # still a normal image type


def _chessboard(angle_deg, square_px=40, size=(800, 600), dark=20.0, light=160.0, blur_px=1.0, seed=0):
    """A rotated chessboard (4x supersampled, blurred, noisy): X-corners and edges, no laser."""
    W, H = size
    yy, xx = np.mgrid[0: H * 4, 0: W * 4] / 4.0
    a = np.radians(angle_deg)
    x = (xx - W / 2) * np.cos(a) + (yy - H / 2) * np.sin(a)
    y = -(xx - W / 2) * np.sin(a) + (yy - H / 2) * np.cos(a)
    b = np.where(((np.floor(x / square_px) + np.floor(y / square_px)) % 2) == 0, dark, light).astype(np.float32)
    b = cv2.GaussianBlur(cv2.resize(b, (W, H), interpolation=cv2.INTER_AREA), (0, 0), blur_px)
    return np.clip(b + np.random.default_rng(seed).normal(0, 2.0, b.shape), 0, 255)


@pytest.mark.parametrize("angle", [20, 30])
def test_laser_off_chessboard_gives_no_line(angle):
    # X-corners of a chessboard are short ridge fragments, not a line: nothing is reported
    img = _chessboard(angle).astype(np.uint8)
    for orient in ("horizontal", "auto"):
        p = extract_stripe(img, StripeParams(orientation=orient))
        assert len(p) == 0, (orient, len(p))


def test_short_fragments_are_dropped():
    rng = np.random.default_rng(12)
    st = synthetic_stripe(width=640, height=240, rng=rng, sigma_px=2.0, read_noise_dn=2.0, speckle=0.05,
                          amplitude_dn=150.0, gaps=((100, 300), (308, 500)))  # an 8-column piece at 300..307
    p = extract_stripe(st.image)
    u = np.rint(p.u).astype(int)
    assert not np.any((u >= 300) & (u < 308))
    rms, cov, false = _score(p, st)
    assert false == 0 and np.mean(np.isin(np.r_[0:100, 500:640], u)) > 0.99
    u0 = np.rint(extract_stripe(st.image, StripeParams(min_run_px=0)).u)  # without the run filter: kept
    assert np.count_nonzero((u0 >= 300) & (u0 < 308)) >= 3


@pytest.mark.parametrize("angle, expected", [(42.0, "horizontal"), (49.0, "vertical")])
def test_auto_orientation_follows_the_line_angle(angle, expected):
    # a line closer to the rows than to the columns is read per column, whatever the image's
    # aspect ratio (640x512: column/row fractions would tip at 38.7 deg)
    rng = np.random.default_rng(13)
    k = np.tan(np.radians(angle))
    st = synthetic_stripe(width=640, height=512, rng=rng, sigma_px=1.8, read_noise_dn=2.0, speckle=0.05,
                          amplitude_dn=150.0, centre=lambda u: 256.0 + k * (u - 320.0))
    p = extract_stripe(st.image, StripeParams(orientation="auto"))
    assert p.orientation == expected
    # the points lie on the true line
    d = np.abs(p.v - (256.0 + k * (p.u - 320.0))) / np.hypot(1.0, k)
    assert len(p) > 300 and np.sqrt(np.mean(d**2)) < 0.05


def test_line_on_an_intensity_step_is_flagged_edge():
    # a line along a black/white boundary (a printed edge, a shadow): its intensity centre is
    # pulled towards the bright side, so the points are flagged, not silently kept
    rng = np.random.default_rng(14)
    st = synthetic_stripe(width=640, height=240, rng=rng, sigma_px=2.0, read_noise_dn=2.0, speckle=0.05,
                          amplitude_dn=100.0, background_dn=10.0, centre=lambda u: 120.3 + 0 * u)
    img = st.image.astype(float)
    img[:, 320:][122:, :] += 60.0  # right half: bright below the line (step 2 px under the centre)
    img = np.clip(img, 0, 255).astype(np.uint8)
    p = extract_stripe(img)
    col = np.rint(p.u).astype(int)
    edge = (p.flags & FLAG_EDGE) > 0
    assert edge[col >= 340].mean() > 0.95 and edge[col < 300].mean() < 0.01
