"""Review workspace: sessions from the recordings folder and the catalog, details, add/remove,
replay request."""
from __future__ import annotations

import numpy as np
import pytest

from app.context import AppContext
from app.review.sessions import list_sessions, session_details
from app.review.workspace import ReviewWorkspace
from core.frame import Frame
from core.io.catalog import open_catalog
from core.io.recording import RecordingWriter


def _rec(folder, n=5, value=40, close=True):
    w = RecordingWriter(folder, "sim:cell", {"seed": 0})
    for i in range(n):
        w.append(Frame(i, i * 0.05, np.full((32, 40), value + i, np.uint8)))
    if close:
        w.close()
    return folder


@pytest.fixture
def ctx(tmp_path, monkeypatch):
    monkeypatch.setenv("WELDSCOPE_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.setenv("WELDSCOPE_DATA_DIR", str(tmp_path / "data"))
    return AppContext()


def test_list_merges_folder_and_catalog(ctx, tmp_path):
    rdir = ctx.data_dir / "recordings"
    a = _rec(rdir / "a", n=5)
    b = _rec(tmp_path / "elsewhere" / "b", n=3)
    unclosed = _rec(rdir / "c", n=2, close=False)
    cat = open_catalog(ctx.data_dir)
    cat.add("recording", b, created="2030-01-01T00:00:00+00:00", summary={"frames": 3, "duration_s": 0.1})
    cat.add("scan", tmp_path / "gone.ply", created="2000-01-01T00:00:00+00:00")
    rows = {r.name: r for r in list_sessions(rdir, cat.path)}
    assert set(rows) == {"a", "b", "c", "gone.ply"}
    assert rows["a"].frames == 5 and rows["a"].duration_s == pytest.approx(0.2) and rows["a"].status == "on disk"
    assert rows["b"].indexed and rows["b"].status == "indexed" and rows["b"].frames == 3
    assert rows["c"].status == "not closed" and rows["c"].duration_s == pytest.approx(0.05)
    assert rows["gone.ply"].status == "missing"
    assert list(rows)[0] == "b"                                  # newest first
    info = session_details(a)
    assert info["frames"] == 5 and info["thumbnail"].shape == (32, 40) and int(info["thumbnail"][0, 0]) == 40
    assert session_details(unclosed)["warnings"]                  # recovered frames are reported


def test_workspace_lists_details_adds_removes_and_replays(qtbot, ctx, tmp_path):
    rdir = ctx.data_dir / "recordings"
    a = _rec(rdir / "a", n=4)
    requested = []
    ctx.request_source = lambda spec: requested.append(spec)     # no runner in this test
    ws = ReviewWorkspace(ctx)
    qtbot.addWidget(ws)
    with qtbot.waitSignal(ws.sessions_loaded, timeout=5000):
        pass
    assert [r.name for r in ws.rows] == ["a"]
    qtbot.waitUntil(lambda: ws.details is not None, timeout=5000)
    assert ws.details["frames"] == 4 and ws.thumb.image_size() == (40, 32)
    assert ws.replay_button.isEnabled() and not ws.remove_button.isEnabled()
    other = _rec(tmp_path / "b", n=2)
    with qtbot.waitSignal(ws.sessions_loaded, timeout=5000):
        ws.add_folder(other)
    assert {r.name for r in ws.rows} == {"a", "b"}
    assert ws.select_path(str(other)) and ws.remove_button.isEnabled()
    with qtbot.waitSignal(ws.replay_requested, timeout=1000):
        ws.replay_selected()
    assert requested == [f"replay:{other.resolve()}"]
    with qtbot.waitSignal(ws.sessions_loaded, timeout=5000):
        ws.remove_selected()
    assert {r.name for r in ws.rows} == {"a"} and other.exists()      # files stay
    from core.errors import InputError

    with pytest.raises(InputError, match="not a Weldscope recording"):
        ws.add_folder(tmp_path)
