"""SourceRunner: newest-frame hand-over (drops when the GUI is behind), measured rate,
technician error messages, bounded stop."""
from __future__ import annotations

import time

import pytest

from app.context import AppContext
from app.source_runner import (SourceRunner, default_recording_folder, live_reader_threads, stop_all_readers,
                               technician_message)
from core.errors import InputError


@pytest.fixture
def ctx(tmp_path, monkeypatch):
    monkeypatch.setenv("WELDSCOPE_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.setenv("WELDSCOPE_DATA_DIR", str(tmp_path / "data"))
    yield AppContext()
    assert stop_all_readers(3000)               # never leave a reader thread behind




def _recording(folder, value: int, n: int = 30):
    """A small synthetic recording whose frames are all ``value`` (fast to open and replay)."""
    import numpy as np

    from core.frame import Frame
    from core.io.recording import RecordingWriter

    with RecordingWriter(folder, "test", {}) as w:
        for i in range(n):
            w.append(Frame(i, i * 0.04, np.full((48, 64), value, np.uint8)))
    return folder


def test_drops_frames_when_gui_is_behind_and_stops_bounded(qtbot, ctx, tmp_path):
    rec = _recording(tmp_path / "a", 10, n=120)                # 25 fps, 4.8 s
    runner = SourceRunner(ctx)
    assert ctx.source_runner is runner
    got = []
    ctx.frame_arrived.connect(got.append)
    processed = []
    runner.add_processor(lambda f: processed.append(f.index))  # reader thread, every frame
    runner.add_processor(lambda f: 1 / 0)                      # a broken one is contained
    runner.open(f"replay:{rec}")                               # at the recorded rate
    qtbot.waitUntil(lambda: len(got) >= 3, timeout=10000)
    last = got[-1].index
    time.sleep(1.0)                              # the GUI thread is "busy": no events processed
    n = len(got)
    qtbot.waitUntil(lambda: len(got) > n, timeout=3000)
    # the first frame after the busy spell is the newest one, not the next of the backlog
    assert got[n].index - last >= 15
    assert runner.frames_dropped >= 15
    assert 15 < runner.fps < 40
    # processors saw every frame read, including the dropped ones
    assert processed[: runner.frames_read - 1] == list(range(runner.frames_read - 1))
    t0 = time.monotonic()
    assert runner.shutdown(3000)
    assert time.monotonic() - t0 < 3.5
    assert runner.live_threads() == 0


def test_switching_source_does_not_block_and_ignores_old_frames(qtbot, ctx, tmp_path):
    a, b = _recording(tmp_path / "a", 10), _recording(tmp_path / "b", 200)
    runner = SourceRunner(ctx)
    got = []
    ctx.frame_arrived.connect(got.append)
    runner.open(f"replay:{a}", realtime=False, loop=True)
    qtbot.waitUntil(lambda: len(got) >= 3, timeout=10000)
    got.clear()
    t0 = time.monotonic()
    runner.open(f"replay:{b}", realtime=False, loop=True)     # the old stream is still running
    assert time.monotonic() - t0 < 0.2          # no wait on the GUI thread
    qtbot.waitUntil(lambda: len(got) >= 3, timeout=10000)
    # nothing of the old stream was delivered after the switch
    assert {int(f.image[0, 0]) for f in got} == {200}
    assert runner.shutdown(3000) and runner.live_threads() == 0
    assert live_reader_threads() == 0


def test_camera_missing_gives_message(qtbot, ctx):
    runner = SourceRunner(ctx)
    errors = []
    ctx.source_error.connect(errors.append)
    runner.open("camera:9")
    qtbot.waitUntil(lambda: bool(errors), timeout=10000)
    assert "No camera" in errors[0] and runner.state == "error"
    assert runner.shutdown(3000)


def test_recording_needs_a_source(ctx, tmp_path):
    runner = SourceRunner(ctx)
    with pytest.raises(InputError, match="choose a source"):
        runner.start_recording()
    f = default_recording_folder(tmp_path, "replay:/a/b/my rec")
    assert f.parent == tmp_path / "recordings" and f.name.endswith("_my-rec")


def test_technician_messages():
    assert technician_message(InputError("No camera at index 0."), "camera:0") == "No camera at index 0."
    msg = technician_message(ZeroDivisionError("x"), "sim")
    assert "internal error" in msg and "sim" in msg
    assert "Check the file" in technician_message(FileNotFoundError(2, "No such file"), "replay:/x")


def test_recording_closed_and_indexed_when_runner_shuts_down(qtbot, ctx, tmp_path):
    from core.io.catalog import open_catalog
    from core.io.recording import open_recording

    src = _recording(tmp_path / "src", 77, n=200)
    runner = SourceRunner(ctx)
    runner.open(f"replay:{src}")
    qtbot.waitUntil(lambda: runner.state == "running", timeout=10000)
    changes = []
    runner.recording_changed.connect(lambda on, folder: changes.append((on, folder)))
    folder = runner.start_recording(tmp_path / "rec")
    qtbot.waitUntil(lambda: runner.recorded_frames >= 3, timeout=10000)
    assert runner.recording and changes[0] == (True, str(folder))
    assert runner.shutdown(3000)                 # e.g. the window closes while recording
    rec = open_recording(folder)
    assert rec.manifest["closed"] and rec.warnings == []
    assert len(rec) >= 3 and int(rec.frame(0).image[0, 0]) == 77
    entry = open_catalog(ctx.data_dir).get(str(folder))
    assert entry is not None and entry.kind == "recording" and entry.summary["frames"] == len(rec)


def test_replay_holds_at_end_and_can_be_stepped_back(qtbot, ctx, tmp_path):
    rec = _recording(tmp_path / "a", 5, n=8)
    runner = SourceRunner(ctx)
    got = []
    ctx.frame_arrived.connect(got.append)
    runner.open(f"replay:{rec}")
    qtbot.waitUntil(lambda: runner.state == "ended", timeout=10000)
    assert runner.live_threads() == 1                     # held, not finished
    src = runner.source
    assert len(src) == 8
    got.clear()
    src.seek(2)
    src.step()
    qtbot.waitUntil(lambda: bool(got), timeout=5000)
    assert got[0].index == 2 and runner.state == "running"
    t0 = time.monotonic()
    assert runner.shutdown(3000)                          # a paused read ends promptly
    assert time.monotonic() - t0 < 1.0


def test_recovered_recording_warning_stays_on_screen(qtbot, ctx, tmp_path):
    """A recording cut short by a crash replays with its 'recovered N frames' warning kept visible."""
    import json

    rec = _recording(tmp_path / "cut", 20, n=6)
    m = json.loads((rec / "manifest.json").read_text())
    m["closed"] = False
    (rec / "manifest.json").write_text(json.dumps(m))
    runner = SourceRunner(ctx)
    errors = []
    ctx.source_error.connect(errors.append)
    runner.open(f"replay:{rec}")
    qtbot.waitUntil(lambda: bool(errors), timeout=10000)
    assert "recovered 6 complete frames" in errors[0]
    assert runner.shutdown(3000)
