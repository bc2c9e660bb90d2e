"""Frame sources: simulated, replay (pause/step/seek, rates), camera error message."""
from __future__ import annotations

import time

import numpy as np
import pytest

from core.errors import InputError
from core.frame import Frame
from core.io.recording import RecordingWriter
from core.sources import CameraSource, ReplaySource, SimulatedSource, open_source


class _TinyScene:
    name = "tiny"
    nominal_fps = 50.0
    n_frames = 5

    def render(self, i):
        return Frame(i, 0.0, np.full((8, 8), i, np.uint8), meta={"truth": {"i": i}})


def test_simulated_source_rate_and_loop():
    src = SimulatedSource(_TinyScene(), realtime=True, loop=True, frames=12)
    t = time.perf_counter()
    frames = list(src)
    dt = time.perf_counter() - t
    assert [int(f.image[0, 0]) for f in frames] == [0, 1, 2, 3, 4] * 2 + [0, 1]
    assert [f.index for f in frames] == list(range(12))
    assert frames[3].t_s == pytest.approx(3 / 50.0)
    assert dt >= 11 / 50.0 * 0.9  # paced at 50 fps


def _record(folder, n=10, fps=100.0):
    with RecordingWriter(folder, "test") as w:
        for i in range(n):
            w.append(Frame(i, i / fps, np.full((8, 8), i, np.uint8)))


def test_replay_fast_and_realtime(tmp_path):
    _record(tmp_path / "r", 10, fps=100.0)
    fast = ReplaySource(str(tmp_path / "r"), realtime=False)
    assert len(fast) == 10 and fast.nominal_fps == pytest.approx(100.0)
    t = time.perf_counter()
    assert [int(f.image[0, 0]) for f in ReplaySource(str(tmp_path / "r"), realtime=True)] == list(range(10))
    assert time.perf_counter() - t >= 0.09 * 0.9


def test_replay_pause_step_seek(tmp_path):
    _record(tmp_path / "r", 10)
    src = ReplaySource(str(tmp_path / "r"), realtime=False)
    src.seek(7)
    assert int(src.read().image[0, 0]) == 7
    src.pause()
    src.step()
    assert int(src.read().image[0, 0]) == 8  # one step while paused
    import threading

    got = []
    th = threading.Thread(target=lambda: got.append(src.read()))
    th.start()
    time.sleep(0.2)
    assert not got  # blocked while paused
    src.resume()
    th.join(2)
    assert int(got[0].image[0, 0]) == 9
    assert src.read() is None


def test_camera_absent_message():
    with pytest.raises(InputError, match="No camera"):
        CameraSource(97)


def test_open_source_specs(tmp_path):
    _record(tmp_path / "r", 3)
    assert isinstance(open_source(f"replay:{tmp_path / 'r'}", realtime=False), ReplaySource)
    with pytest.raises(InputError, match="Unknown source"):
        open_source("bogus:1")
    with pytest.raises(InputError, match="Unknown simulated scene"):
        open_source("sim:no-such-scene")
