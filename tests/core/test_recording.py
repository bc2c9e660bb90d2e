"""Recording format v1: round trip, side streams, and recovery after a kill mid-frame."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from core.errors import InputError
from core.frame import Frame
from core.io.recording import RecordingWriter, describe, open_recording
from core.sources import ReplaySource


def _frames(n, rng, stereo=False, dtype=np.uint8):
    for i in range(n):
        img = rng.integers(0, 255 if dtype == np.uint8 else 4095, (48, 64), dtype=dtype)
        right = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8) if stereo else None
        if stereo:
            img = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
        yield Frame(i, i * 0.04, img, right, meta={"encoder_mm": i * 0.4, "truth": {"v": [1.5, float("nan")]}})


def test_round_trip_grey_16bit_and_events(tmp_path, rng):
    frames = list(_frames(5, rng, dtype=np.uint16))
    with RecordingWriter(tmp_path / "r", "sim:test", {"gain": 2}) as w:
        for f in frames:
            w.append(f)
        w.append_event("link", {"seq": 1, "dy_um": 12})
    rec = open_recording(tmp_path / "r")
    assert len(rec) == 5 and not rec.warnings
    for a, b in zip(frames, rec):
        assert b.image.dtype == np.uint16
        np.testing.assert_array_equal(a.image, b.image)
        assert b.t_s == pytest.approx(a.t_s)
        assert b.meta["encoder_mm"] == pytest.approx(a.meta["encoder_mm"])
    assert rec.events("link") == [{"seq": 1, "dy_um": 12}]
    d = describe(tmp_path / "r")
    assert d["frames"] == 5 and d["closed"] and d["fps"] == pytest.approx(25.0)
    assert d["event_streams"] == ["link"]


def test_round_trip_stereo(tmp_path, rng):
    frames = list(_frames(3, rng, stereo=True))
    with RecordingWriter(tmp_path / "s", "sim:pair") as w:
        for f in frames:
            w.append(f)
    rec = open_recording(tmp_path / "s")
    assert rec.manifest["stereo"] is True
    got = rec.frame(2)
    np.testing.assert_array_equal(got.right, frames[2].right)
    np.testing.assert_array_equal(got.image, frames[2].image)


def test_refuses_to_overwrite(tmp_path, rng):
    with RecordingWriter(tmp_path / "r", "x") as w:
        w.append(next(_frames(1, rng)))
    with pytest.raises(InputError, match="not empty"):
        RecordingWriter(tmp_path / "r", "x")
    assert len(open_recording(tmp_path / "r")) == 1


def test_truncated_mid_frame_replays_complete_frames(tmp_path, rng):
    folder = tmp_path / "t"
    with RecordingWriter(folder, "x") as w:
        for f in _frames(6, rng):
            w.append(f)
    # Simulate a crash: manifest not closed, last index line cut, last PNG truncated.
    m = json.loads((folder / "manifest.json").read_text())
    m["closed"], m["frame_count"] = False, None
    (folder / "manifest.json").write_text(json.dumps(m))
    idx = (folder / "index.jsonl").read_bytes()
    (folder / "index.jsonl").write_bytes(idx[: len(idx) - 40])
    png = folder / "frames" / "000004.png"
    png.write_bytes(png.read_bytes()[:50])
    rec = open_recording(folder)
    assert len(rec) == 4  # frame 5 line cut, frame 4 image damaged
    assert rec.warnings and "recovered 4" in rec.warnings[0]
    src = ReplaySource(str(folder), realtime=False)
    assert [f.index for f in src] == [0, 1, 2, 3]


def test_killed_writer_process_leaves_replayable_recording(tmp_path):
    """Kill -9 a process that is recording: the folder replays up to its last complete frame."""
    folder = tmp_path / "killed"
    code = textwrap.dedent(f"""
        import numpy as np, time
        from core.frame import Frame
        from core.io.recording import RecordingWriter
        w = RecordingWriter({str(folder)!r}, "sim:kill", sync_every_s=0.0)
        i = 0
        while True:
            w.append(Frame(i, i * 0.01, np.full((240, 320), i % 255, np.uint8)))
            i += 1
    """)
    env = dict(os.environ, PYTHONPATH=os.getcwd())
    proc = subprocess.Popen([sys.executable, "-c", code], env=env)
    deadline = time.time() + 20
    while time.time() < deadline:
        p = folder / "index.jsonl"
        if p.exists() and p.read_bytes().count(b"\n") >= 10:
            break
        time.sleep(0.05)
    proc.kill()
    proc.wait()
    rec = open_recording(folder)
    assert len(rec) >= 10
    assert rec.warnings and "not closed properly" in rec.warnings[0]
    for i, f in enumerate(rec):
        assert f.index == i and int(f.image[0, 0]) == i % 255


def test_not_a_recording(tmp_path):
    with pytest.raises(InputError, match="no manifest"):
        open_recording(tmp_path)
    (tmp_path / "manifest.json").write_text('{"format": "other"}')
    with pytest.raises(InputError, match="not a Weldscope recording"):
        open_recording(tmp_path)


def test_atomic_write_keeps_old_file_on_failure_and_normal_permissions(tmp_path):
    import stat

    from core.io.atomic import write_json_atomic

    p = tmp_path / "cal.json"
    write_json_atomic(p, {"a": 1})
    assert stat.S_IMODE(p.stat().st_mode) & 0o044  # readable by others like any saved file
    with pytest.raises(TypeError):
        write_json_atomic(p, {"a": object()})
    assert json.loads(p.read_text()) == {"a": 1}
    assert [q.name for q in tmp_path.iterdir()] == ["cal.json"]  # no temp file left behind


def test_gap_in_the_middle_is_reported(tmp_path, rng):
    folder = tmp_path / "g"
    with RecordingWriter(folder, "x") as w:
        for f in _frames(5, rng):
            w.append(f)
    lines = (folder / "index.jsonl").read_bytes().split(b"\n")
    del lines[2]  # frame 2's index line lost
    (folder / "index.jsonl").write_bytes(b"\n".join(lines))
    rec = open_recording(folder)
    assert [e.index for e in rec.entries] == [0, 1, 3, 4]
    assert any("gap" in w for w in rec.warnings)


def test_cli_sim_info_and_bad_paths(tmp_path, capsys):
    from app.cli import main

    assert main(["sim", "cell", "--out", str(tmp_path / "r"), "--frames", "2"]) == 0
    assert main(["info", str(tmp_path / "r"), "--json"]) == 0
    d = json.loads(capsys.readouterr().out.split("\n", 1)[1])
    assert d["frames"] == 2 and d["closed"]
    assert main(["sim", "cell", "--out", str(tmp_path / "z"), "--frames", "0"]) == 2
    assert main(["sim", "cell", "--out", "/proc/weldscope-cannot-write", "--frames", "1"]) == 2
    err = capsys.readouterr().err
    assert "--frames must be at least 1" in err and "Check the path" in err and "Traceback" not in err


def test_derived_metadata_can_be_left_out(tmp_path, rng):
    f = next(_frames(1, rng))
    f.meta["profile"] = {"x_mm": list(range(1000))}
    with RecordingWriter(tmp_path / "d", "x", exclude_meta=("profile",)) as w:
        w.append(f)
    got = open_recording(tmp_path / "d").frame(0)
    assert "profile" not in got.meta and got.meta["encoder_mm"] == pytest.approx(0.0)
    assert "profile" in f.meta  # the live frame itself is untouched
