"""Target detection against the simulator's truth: accuracy, canonical order, diagnosis, files."""
from __future__ import annotations

import time

import cv2
import numpy as np
import pytest
from scipy.ndimage import distance_transform_edt

from calibration_targets.spec import TargetSpec, find_target
from core.calib.detect import detect_files, detect_target, list_images, read_image
from core.camera import CameraModel
from core.errors import InputError
from core.sim.board import pose_from_params, render_board


@pytest.fixture(scope="module")
def cam():
    return CameraModel.paper_default()


def _render(cam, spec, dist_mm, centre, tilt_deg, axis, roll_deg, seed=0, **kw):
    T = pose_from_params(cam, spec, dist_mm, centre, np.deg2rad(tilt_deg), axis, np.deg2rad(roll_deg))
    rng = np.random.default_rng(seed)
    opts = dict(read_noise_dn=2.0, blur_sigma_px=0.8, background="room", hand=True)
    opts.update(kw)
    return render_board(cam, T, spec, rng=rng, **opts)


def test_chessboard_accuracy_order_and_speed(cam):
    spec = find_target("chessboard_9x6_7mm")
    for roll in (10.0, 100.0, 190.0, 280.0):  # every quarter turn: same physical origin
        img, truth = _render(cam, spec, 520, (700, 480), 30, 0.8, roll)
        det = detect_target(img, spec)
        assert det.found and not det.orientation_ambiguous
        err = np.linalg.norm(det.image_points - truth["corners_px"], axis=1)
        assert np.sqrt((err ** 2).mean()) < 0.06 and err.max() < 0.2, (roll, err.max())
    t = min(_timed(lambda: detect_target(img, spec)) for _ in range(3))
    assert t < 1.5  # bar is 150 ms (bench camera); this guards only against a gross regression


def _timed(fn):
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def test_odd_odd_board_is_flagged_ambiguous_but_consistent(cam):
    spec = TargetSpec("chessboard", 6, 8, square_mm=6.0)  # 7 x 9 squares: symmetric under a half turn
    img, truth = _render(cam, spec, 560, None, 25, 0.3, 5)
    det = detect_target(img, spec)
    assert det.found and det.orientation_ambiguous
    g = truth["corners_px"]
    err = min(np.abs(det.image_points - g).max(), np.abs(det.image_points - g[::-1]).max())
    assert err < 0.2


def test_charuco_partial_view(cam):
    spec = find_target("charuco_9x6_7mm")
    # shifted so that part of the board leaves the image
    img, truth = _render(cam, spec, 480, (1180, 500), 25, 1.2, 15)
    det = detect_target(img, spec)
    assert det.found
    assert 6 <= det.n_points < spec.n_points
    g = truth["corners_px"][det.point_ids]
    err = np.linalg.norm(det.image_points - g, axis=1)
    assert np.sqrt((err ** 2).mean()) < 0.08 and err.max() < 0.3
    assert np.allclose(det.object_points, spec.object_points()[det.point_ids])


@pytest.mark.parametrize("name", ["acircles_4x11_5mm", "circles_7x6_8mm"])
def test_circle_grids(cam, name):
    spec = find_target(name)
    img, truth = _render(cam, spec, 500, None, 20, 0.4, 170)
    det = detect_target(img, spec)
    assert det.found
    g = truth["corners_px"]
    if det.orientation_ambiguous:  # symmetric grid: a half turn is indistinguishable
        e = min(np.abs(det.image_points - g).max(), np.abs(det.image_points - g[::-1]).max())
    else:
        e = np.abs(det.image_points - g).max()
    assert e < 0.25  # centroid of a projected circle is biased from the projected centre


def test_wrong_board_size_is_explained(cam):
    board = find_target("chessboard_9x6_7mm")
    img, _ = _render(cam, board, 520, None, 20, 0.5, 5)
    told_squares = TargetSpec("chessboard", 10, 7, square_mm=7.0)  # the user counted squares
    det = detect_target(img, told_squares, diagnose=True)
    assert not det.found
    assert "9 x 6 inner corners" in det.message and "--cols 9 --rows 6" in det.message


def test_file_formats_colour_and_depth(tmp_path, cam):
    spec = find_target("chessboard_9x6_7mm")
    img, truth = _render(cam, spec, 520, None, 30, 0.5, 10, color=True)
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    cv2.imwrite(str(tmp_path / "a.png"), img)
    cv2.imwrite(str(tmp_path / "b.JPG"), img, [cv2.IMWRITE_JPEG_QUALITY, 95])
    cv2.imwrite(str(tmp_path / "c.bmp"), grey)
    cv2.imwrite(str(tmp_path / "d.tiff"), (grey.astype(np.uint16) * 257))  # 16 bit
    (tmp_path / "notes.txt").write_text("not an image")
    files = list_images(tmp_path)
    assert [p.name for p in files] == ["a.png", "b.JPG", "c.bmp", "d.tiff"]
    assert read_image(files[3]).dtype == np.uint16
    dets = detect_files(files, spec)
    for d in dets:
        assert d.found, d.name
        assert np.abs(d.image_points - truth["corners_px"]).max() < 0.25, d.name


def test_bad_files_are_named(tmp_path, cam):
    with pytest.raises(InputError, match="No images"):
        list_images(tmp_path)
    with pytest.raises(InputError, match="does not exist"):
        list_images(tmp_path / "missing")
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    with pytest.raises(InputError, match="broken.png"):
        read_image(bad)
    (tmp_path / "empty.jpg").write_bytes(b"")
    with pytest.raises(InputError, match="empty.jpg.*empty"):
        read_image(tmp_path / "empty.jpg")
    spec = find_target("chessboard_9x6_7mm")
    dets = detect_files([bad], spec, skip_unreadable=True)
    assert not dets[0].found and "broken.png" in dets[0].message
    a = np.zeros((480, 640), np.uint8)
    b = np.zeros((512, 640), np.uint8)
    cv2.imwrite(str(tmp_path / "x1.png"), a)
    cv2.imwrite(str(tmp_path / "x2.png"), a)
    cv2.imwrite(str(tmp_path / "y.png"), b)
    with pytest.raises(InputError, match=r"y\.png is 640x512"):
        detect_files([tmp_path / "x1.png", tmp_path / "x2.png", tmp_path / "y.png"], spec)


def test_real_photos_detect(real_data):
    """The six real 640x480 photos (6 x 8 inner corners, room and hand in view)."""
    spec = find_target("chessboard_6x8_40mm")
    files = list_images(real_data / "laser_on_chessboard")
    dets = detect_files(files, spec)
    assert len(dets) == 6
    assert sum(d.found for d in dets) == 6, [d.message for d in dets if not d.found]
    for f, d in zip(files, dets):
        full = detect_target(read_image(f), spec, refine="subpix")  # every corner, cornerSubPix only
        g = full.image_points.reshape(8, 6, 2)  # sub-pixel corners on a 40 mm grid: neighbours 20-60 px apart
        step = np.linalg.norm(np.diff(g, axis=1), axis=2)
        assert 15 < step.min() and step.max() < 80
        # The green laser line crosses the board in every photo (independent truth: green pixels).
        img = read_image(f).astype(int)
        laser = (img[..., 1] - img[..., 2]) > 60
        dist = distance_transform_edt(~laser)
        px = np.round(full.image_points).astype(int)
        near = dist[px[:, 1], px[:, 0]]
        dropped = np.setdiff1d(np.arange(48), d.point_ids)
        assert d.n_points >= 40 and d.note, (f.name, d.n_points)
        assert set(np.nonzero(near <= 5)[0]) <= set(dropped), (f.name, near[d.point_ids].min())
        assert (near[dropped] > 20).sum() <= 3, (f.name, near[dropped])


def test_origin_is_right_when_its_outer_square_is_outside_the_image(cam):
    """QA issue 3 re-check: with the square beyond corner 0 outside the image (every corner in
    view), the half turn went unnoticed and the points came back reversed; the squares at the
    other two ends decide then."""
    spec = find_target("chessboard_12x9_5mm")
    checked = 0
    for roll, xs in ((180.0, np.linspace(800, 835, 8)), (0.0, np.linspace(455, 490, 8))):
        for cx in xs:
            T = pose_from_params(cam, spec, 300, (cx, 512), np.deg2rad(25), 0.3, np.deg2rad(roll))
            img, truth = render_board(cam, T, spec, rng=np.random.default_rng(1), read_noise_dn=1.0, blur_sigma_px=0.7)
            t = truth["corners_px"]
            if not (t.min() > 12 and t[:, 0].max() < 1267 and t[:, 1].max() < 1011):
                continue
            g = t.reshape(spec.rows, spec.cols, 2)
            beyond = g[0, 0] + 0.5 * (g[0, 0] - g[1, 1])
            if 0 <= beyond[0] < 1279 and 0 <= beyond[1] < 1023:
                continue                      # the first pair can decide: not the case under test
            det = detect_target(img, spec)
            assert det.found and not det.orientation_ambiguous
            assert np.linalg.norm(det.image_points - t[det.point_ids], axis=1).max() < 0.1, (roll, cx)
            checked += 1
    assert checked >= 1
