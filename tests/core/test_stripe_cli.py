"""``weldscope stripe`` on image files, including the real laser-on-chessboard photos."""
from __future__ import annotations

import json

import cv2
import numpy as np

from app.cli import main
from core.sim.laser_scenes import synthetic_stripe


def test_stripe_json_one_entry_per_image_in_order(tmp_path, capsys):
    rng = np.random.default_rng(1)
    st = synthetic_stripe(width=640, height=240, rng=rng, sigma_px=2.0, read_noise_dn=2.0, speckle=0.05, amplitude_dn=200.0)
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    cv2.imwrite(str(a), st.image)
    cv2.imwrite(str(b), np.ascontiguousarray(st.image[:, ::-1]))
    assert main(["stripe", str(a), str(b), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [e["image"] for e in doc["images"]] == [str(a), str(b)]
    pts = np.array(doc["images"][0]["points"])
    assert pts.shape[1] == 5 and len(pts) >= 630
    err = pts[:, 1] - st.v_true[pts[:, 0].astype(int)]
    assert np.sqrt(np.mean(err**2)) < 0.03
    pts_b = np.array(doc["images"][1]["points"])  # the mirrored image: column u holds column 639-u
    err_b = pts_b[:, 1] - st.v_true[639 - pts_b[:, 0].astype(int)]
    assert np.sqrt(np.mean(err_b**2)) < 0.03


def test_stripe_without_line_warns_and_fails(tmp_path, capsys):
    img = np.full((240, 320), 12, np.uint8)
    p = tmp_path / "dark.png"
    cv2.imwrite(str(p), img)
    assert main(["stripe", str(p), "--json"]) == 1
    out = capsys.readouterr()
    assert json.loads(out.out)["images"][0]["points"] == []
    assert "no laser line found" in out.err


def test_stripe_unreadable_file(tmp_path, capsys):
    p = tmp_path / "broken.png"
    p.write_bytes(b"not a png")
    assert main(["stripe", str(p)]) == 2
    assert "broken.png" in capsys.readouterr().err


def test_stripe_on_real_laser_photos(real_data, capsys):
    files = sorted((real_data / "laser_on_chessboard").glob("*.jpg"))
    assert main(["stripe", *map(str, files), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["images"]) == len(files) == 6
    for e in doc["images"]:
        # the green line runs down the whole 480-row image (board, wall and floor)
        assert e["orientation"] == "vertical" and e["channel"] == "green excess"
        pts = np.array(e["points"])
        assert len(pts) > 300
        # one point per row, on a nearly straight line: residual to a robust line fit is small
        v, u = pts[:, 1], pts[:, 0]
        on_board = (v > 100) & (v < 330)
        k = np.polyfit(v[on_board], u[on_board], 1)
        r = u[on_board] - np.polyval(k, v[on_board])
        assert np.median(np.abs(r)) < 0.5
