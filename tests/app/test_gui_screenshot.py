"""``weldscope screenshot`` grabs the whole window with a rendered 3-D view and the live image."""
from __future__ import annotations

import json

import numpy as np
import pytest
from PySide6.QtGui import QImage

import app.workers as workers
from app.cli import main

pytestmark = pytest.mark.gl


def test_screenshot_inspect(tmp_path, monkeypatch, qapp, capsys):
    monkeypatch.setenv("WELDSCOPE_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.setenv("WELDSCOPE_DATA_DIR", str(tmp_path / "data"))
    out = tmp_path / "shot.png"
    code = main(["screenshot", "--out", str(out), "--workspace", "inspect", "--mode", "live",
                 "--wait-s", "0.5", "--size", "1280x800", "--json"])
    assert code == 0
    info = json.loads(capsys.readouterr().out)
    assert info["frames_received"] >= 1 and info["source_error"] == ""
    img = QImage(str(out)).convertToFormat(QImage.Format.Format_RGB888)
    assert (img.width(), img.height()) == (1280, 800)
    a = np.frombuffer(img.constBits(), np.uint8, count=img.bytesPerLine() * img.height())
    a = a.reshape(img.height(), img.bytesPerLine())[:, : img.width() * 3].reshape(img.height(), img.width(), 3)
    assert info["views_3d"] == 1
    x, y, w, h = info["views_3d_rects"][0]
    area = a[y:y + h, x:x + w].astype(float)
    assert area.std() > 10, "3-D view blank in the screenshot"
    assert int(((area.max(axis=2) - area.min(axis=2)) > 90).sum()) > 200   # coloured content (axes, scan)
    assert workers.live_tasks() == 0
    assert not (tmp_path / "config" / "settings.json").exists()      # screenshots never write settings


def test_screenshot_rejects_bad_arguments(tmp_path, monkeypatch, qapp, capsys):
    monkeypatch.setenv("WELDSCOPE_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.setenv("WELDSCOPE_DATA_DIR", str(tmp_path / "data"))
    assert main(["screenshot", "--out", str(tmp_path / "x.jpg")]) == 2
    assert "must name a .png" in capsys.readouterr().err
    assert main(["screenshot", "--out", str(tmp_path / "x.png"), "--size", "10x10"]) == 2
