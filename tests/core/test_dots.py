"""Dot detection, red origin and grid indexing on rendered dot-target images (simulator truth);
the target definition and its printable files."""
from __future__ import annotations

import re

import cv2
import numpy as np
import pytest

from calibration_targets.dot_matrix import DotMatrixTarget, default_target, svg_text, write_pdf, write_svg
from core.calib.dots import DotParams, check_plane_sequence, detect_plane
from core.errors import InputError
from core.sim.dot_planes import DotPlanesScene


@pytest.fixture(scope="module")
def scene():
    return DotPlanesScene(origin_hidden_planes=(3,), occluded_planes={5: "left-half"})


@pytest.fixture(scope="module")
def frames(scene):
    return {p: scene.render_plane(p) for p in (0, 3, 5, 20)}


def truth_table(frame, side):
    return {(int(a), int(b)): np.array([u, v]) for a, b, u, v in frame.meta["truth"][f"dots_{side}"]}


def check_against_truth(det, frame, side, max_mean_px=0.08, max_px=0.35):
    """Every indexed dot has the right (a, b) (within 0.35 px of that dot's true centre)."""
    tr = truth_table(frame, side)
    pd = det.plane_dots()
    errs = []
    for (a, b), uv in zip(pd.index, pd.uv):
        assert (int(a), int(b)) in tr, f"dot indexed ({a}, {b}) is not in view"
        errs.append(np.linalg.norm(uv - tr[(int(a), int(b))]))
    errs = np.asarray(errs)
    assert errs.max() < max_px, f"misindexed or biased dot: {errs.max():.3f} px"
    assert errs.mean() < max_mean_px
    return errs


@pytest.mark.parametrize("plane", [0, 20])
@pytest.mark.parametrize("side", ["left", "right"])
def test_detect_and_index_against_truth(frames, plane, side):
    f = frames[plane]
    img = f.image if side == "left" else f.right
    det = detect_plane(img, default_target(), what=side)
    assert det.status == "ok", det.messages
    check_against_truth(det, f, side)
    tr = truth_table(f, side)
    # nearly every dot fully inside the image is found (border dots touching the edge are dropped)
    inside = [k for k, uv in tr.items() if 8 <= uv[0] <= 591 and 8 <= uv[1] <= 491]
    assert det.n_indexed >= 0.97 * len(inside)
    o = det.origin_uv()
    assert np.linalg.norm(np.array(o) - np.array(f.meta["truth"][f"origin_{side}"])) < 0.3


def test_missing_red_dot_is_refused_with_a_message(frames):
    det = detect_plane(frames[3].image, default_target(), what="left image 4")
    assert det.status == "refused" and "origin_missing" in det.flags
    assert "red origin" in det.messages[0] and "left image 4" in det.messages[0]
    assert det.n_indexed == 0


def test_half_occluded_plane_is_partial_and_correct(frames):
    for side, img in (("left", frames[5].image), ("right", frames[5].right)):
        det = detect_plane(img, default_target(), what=side)
        assert det.status == "partial", det.messages
        assert 0.25 <= det.coverage < 0.9
        check_against_truth(det, frames[5], side)
        assert det.plane_dots().index[:, 0].max() <= 0  # the hidden half (a > 0) has no dots


def test_random_missing_dots_never_misindex(frames, rng):
    f = frames[20]
    img = f.image.copy()
    tr = truth_table(f, "left")
    keys = [k for k in tr if k != (0, 0)]
    gone = [keys[i] for i in rng.choice(len(keys), len(keys) // 10, replace=False)]
    paper = np.median(img.reshape(-1, 3), axis=0).tolist()
    for k in gone:
        cv2.circle(img, tuple(int(round(c)) for c in tr[k]), 9, paper, -1)
    det = detect_plane(img, default_target())
    assert det.usable
    errs = check_against_truth(det, f, "left")
    found = {tuple(int(c) for c in ab) for ab in det.plane_dots().index}
    assert not found & set(gone)
    assert len(errs) > 0.8 * len(tr)


def test_second_red_blob_is_ambiguous(frames):
    f = frames[20]
    img = f.image.copy()
    u, v = (int(round(c)) for c in truth_table(f, "left")[(4, 3)])
    cv2.circle(img, (u, v), 5, (25, 20, 200), -1)
    det = detect_plane(img, default_target())
    assert det.status == "refused" and "origin_ambiguous" in det.flags


def test_greyscale_image_is_refused(frames):
    grey = cv2.cvtColor(frames[20].image, cv2.COLOR_BGR2GRAY)
    det = detect_plane(grey, default_target())
    assert det.status == "refused" and "greyscale" in det.flags and "colour" in det.messages[0]


def test_no_target_in_view():
    det = detect_plane(np.full((500, 600, 3), 120, np.uint8))
    assert det.status == "refused" and "no_dots" in det.flags


def test_plane_sequence_flags_a_plane_indexed_one_column_off():
    """Dots move smoothly across planes; a plane whose indices are shifted by one is marked."""
    from core.calib.dots import PlaneDots

    ab = np.array([(a, b) for a in range(-5, 6) for b in range(-4, 5)])
    planes, ys = [], np.arange(8) * 0.5
    for k, y in enumerate(ys):
        uv = np.column_stack([300 - 27 * ab[:, 0] + 3.0 * y, 250 - 25 * ab[:, 1] + 16.0 * y])
        idx = ab + (np.array([1, 0]) if k == 4 else 0)
        planes.append(PlaneDots(idx, uv))
    bad = check_plane_sequence(planes, ys, spacing_px=26.0)
    assert list(bad) == [4] and bad[4] > 20


def test_params_are_frozen():
    with pytest.raises(Exception):
        DotParams().match_tol = 1.0  # type: ignore[misc]


# ---------------------------------------------------------------- target definition / printing
def test_target_definition_and_world_points():
    t = default_target()
    assert t.pitch_mm == 1.0 and t.a_min < 0 < t.a_max
    w = t.world_points(-2.5, np.array([[3, -4]]))
    np.testing.assert_allclose(w, [[3.0, -2.5, -4.0]])
    assert t.n_dots == t.shape[0] * t.shape[1]
    back = DotMatrixTarget.from_dict(t.to_dict())
    assert back == t
    with pytest.raises(InputError, match="dots would touch"):
        DotMatrixTarget(dot_diameter_mm=1.2)
    with pytest.raises(InputError, match="unknown field"):
        DotMatrixTarget.from_dict({**t.to_dict(), "colour": "red"})


def test_albedo_has_one_red_dot():
    t = default_target()
    x, y = np.meshgrid(np.linspace(-3, 3, 601), np.linspace(-3, 3, 601))
    alb = t.albedo_bgr(x, y)
    red = (alb[..., 2] > 0.5) & (alb[..., 1] < 0.2)
    assert red.any()
    ys, xs = np.nonzero(red)
    assert abs(x[ys, xs].mean()) < 0.01 and abs(y[ys, xs].mean()) < 0.01
    dark = alb[..., 1] < 0.2
    area_mm2 = dark.sum() * (6 / 600) ** 2
    # 5 x 5 whole dots inside, plus half dots on the 4 edges and quarters at the corners = 6 x 6
    assert area_mm2 == pytest.approx(36 * np.pi * 0.2**2, rel=0.03)


def test_svg_is_at_exact_scale(tmp_path):
    t = default_target()
    text = svg_text(t)
    assert 'width="210mm"' in text and 'viewBox="0 0 210 297"' in text
    circles = [(float(a), float(b)) for a, b in re.findall(r'<circle cx="([\d.]+)" cy="([\d.]+)"', text)]
    assert len(circles) == t.n_dots
    red = re.search(r'<circle cx="([\d.]+)" cy="([\d.]+)" r="[\d.]+" fill="#ff0000"', text)
    rx, ry = float(red.group(1)), float(red.group(2))
    xs = np.array([c[0] for c in circles])
    # +a is to the left: the red dot sits a_max columns right of the leftmost dot column
    assert rx - xs.min() == pytest.approx(t.a_max * t.pitch_mm, abs=1e-3)
    bar = re.search(r'<line x1="([\d.]+)" y1="[\d.]+" x2="([\d.]+)"', text)
    assert float(bar.group(2)) - float(bar.group(1)) == pytest.approx(100.0)
    assert write_svg(t, tmp_path / "t.svg").read_text() == text


def test_pdf_is_written_at_a4(tmp_path):
    p = write_pdf(default_target(), tmp_path / "t.pdf")
    data = p.read_bytes()
    assert data.startswith(b"%PDF")
    box = re.search(rb"/MediaBox \[\s*0 0 ([\d.]+) ([\d.]+)", data)
    assert float(box.group(1)) == pytest.approx(210 / 25.4 * 72, abs=0.05)
    assert float(box.group(2)) == pytest.approx(297 / 25.4 * 72, abs=0.05)
