"""The whole seam pipeline on the simulated replica of paper 003's experiment, holds, CLI, training."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from core.seam.deviation import FilterParams
from core.seam.model_file import load_model, save_model
from core.seam.pipeline import SeamConfig, SeamPipeline
from core.seam.training import simulated_windows, train_seam_model
from core.sim.ktig import KtigScene


@pytest.fixture(scope="module")
def model():
    return load_model()


def test_replica_of_the_paper_experiment(model):
    """Torch path crossing the seam from +1.5 to -1.5 mm over 250 mm, 0.2 mm gap, 500 A.

    The bench (``python -m bench seam``) processes every frame; here every 8th frame (94 of
    750) keeps the test short. Bars after the first 20 mm: mean |error| <= 0.03 mm, max <= 0.1 mm.
    """
    scene = KtigScene(seed=21, gap_mm=0.2, current_a=500.0, dev_start_mm=1.5, dev_end_mm=-1.5, travel_mm=250.0)
    # frames 0.53 s apart here, so the filter must not restart its track between them (it does
    # after 0.5 s without a value, which is right live and wrong for a subsampled replay)
    pipe = SeamPipeline(model, SeamConfig(mm_per_px=0.023, filter=FilterParams(max_gap_s=2.0)))
    err, held_after_20 = [], 0
    for i in range(0, scene.n_frames, 8):
        f = scene.render(i)
        r = pipe.process(f)
        s = f.meta["encoder_mm"]
        if s < 20.0:
            continue
        if r.valid:
            err.append(f.meta["truth"]["deviation_mm"] - r.deviation_mm)
        else:
            held_after_20 += 1
    err = np.abs(np.array(err))
    assert len(err) >= 0.95 * (len(err) + held_after_20)
    assert err.mean() <= 0.03 and err.max() <= 0.1, (err.mean(), err.max())


def test_no_seam_means_hold_never_a_guess(model):
    scene = KtigScene(seed=4, no_seam=[(40.0, 50.0)])
    pipe = SeamPipeline(model)
    results = []
    for i in range(105, 170, 2):  # 35 mm .. 56.7 mm
        f = scene.render(i)
        results.append((f.meta["encoder_mm"], f.meta["truth"]["seam_present"], pipe.process(f)))
    inside = [r for s, present, r in results if not present]
    assert len(inside) >= 12
    assert all(not r.valid and r.deviation_mm is None for r in inside)
    assert all(r.reason for r in inside)
    before = [r for s, p, r in results if s < 39.5]
    after = [r for s, p, r in results if s > 52.0]
    assert sum(r.valid for r in before) >= len(before) - 1
    assert sum(r.valid for r in after) >= len(after) - 2  # re-acquired after confirmation


def test_stage_data_for_display(model):
    scene = KtigScene(seed=2)
    pipe = SeamPipeline(model)
    pipe.process(scene.render(299))  # a fresh track is confirmed by its second frame
    r = pipe.process(scene.render(300), keep_stages=True)
    st = r.stages
    assert r.valid and st["arc"].ok and st["roi"].ok and st["seam_point"].ok
    assert st["arc"].mask is not None and st["seam_point"].edges is not None
    assert len(st["seam_point"].curvature) == len(st["seam_point"].contour)
    x, y, w, h = r.roi2
    u, v = scene.render(300).meta["truth"]["seam_uv_px"]
    assert x - 16 <= u <= x + w + 16 and y - 16 <= v <= y + h + 16


def test_cli_seam_json(tmp_path, capsys):
    from app.cli import main

    scene = KtigScene(seed=8)
    paths, truths = [], []
    for i in (150, 420, 690):
        f = scene.render(i)
        p = tmp_path / f"frame_{i}.png"
        cv2.imwrite(str(p), f.image)
        paths.append(str(p))
        truths.append(f.meta["truth"]["deviation_mm"])
    assert main(["seam", *paths, "--mm-per-px", "0.023", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [f["image"] for f in out["frames"]] == paths
    for f, t in zip(out["frames"], truths):
        assert f["deviation_mm"] == pytest.approx(t, abs=0.05)
        assert 0.5 <= f["confidence"] <= 1.0 and f["arc_u_px"] and f["seam_u_px"]
    assert main(["seam", str(tmp_path / "nope.png"), "--json"]) == 2
    capsys.readouterr()
    # QA: a black image printed no JSON (rc 2); every image gets an entry, a hold with its reason
    black = tmp_path / "black.png"
    cv2.imwrite(str(black), np.zeros((1024, 1280), np.uint8))
    assert main(["seam", str(black), "--json"]) == 0
    f = json.loads(capsys.readouterr().out)["frames"]
    assert len(f) == 1 and f[0]["valid"] is False and f[0]["deviation_mm"] is None and "arc" in f[0]["reason"]
    # a missing file among good ones: all printed, the missing one with its error, exit code 2
    assert main(["seam", paths[0], str(tmp_path / "nope.png"), str(black), "--json"]) == 2
    out = capsys.readouterr()
    f = json.loads(out.out)["frames"]
    assert [x["image"] for x in f] == [paths[0], str(tmp_path / "nope.png"), str(black)]
    assert f[0]["valid"] and "does not exist" in f[1]["error"] and not f[2]["valid"]
    assert "does not exist" in out.err
    # QA: an arc ROI outside the image crashed in bilateralFilter; it is an error naming both
    assert main(["seam", paths[0], "--arc-roi", "5000,5000,100,100", "--json"]) == 2
    err = capsys.readouterr().err
    assert "5000,5000,100,100" in err and "1280 x 1024" in err and "Traceback" not in err


def test_cli_track_rejects_rois_outside_the_image(tmp_path, capsys):
    from app.cli import main

    rc = main(["track", "--source", "sim", "--port", str(tmp_path / "no-port"), "--frames", "5",
               "--arc-roi", "5000,5000,100,100"])
    err = capsys.readouterr().err
    assert rc == 2 and "5000,5000,100,100" in err and "1280 x 1024" in err


def test_track_reports_link_events_for_the_technician():
    from app.commands.track import _event_message

    m = _event_message("controller_silent", {"port": "/dev/ttyS1", "silent_ms": 412.0, "last_ack_seq": 95})
    assert "not answering" in m and "412 ms" in m and "95" in m
    m = _event_message("controller_answering", {"port": "/dev/ttyS1", "silent_ms": 5400.0, "unacknowledged": 78})
    assert "answering again after 5.4 s" in m and "78 frames" in m
    assert "takes no data" in _event_message("blocked", {"port": "/dev/ttyS1"})
    assert "lost" in _event_message("disconnected", {"port": "p", "error": "EIO"})


def test_training_from_simulated_labels_detects_the_junction(tmp_path):
    windows, settings = simulated_windows(n_frames=10, n_pos=8, n_neg=10, seed=5)
    m = train_seam_model(windows, settings)
    rep = m.report
    assert rep["held_out"]["hog"]["accuracy"] >= 0.85
    p = save_model(tmp_path / "small.json", m)
    m2 = load_model(p)
    scene = KtigScene(seed=77)  # frames the model has not seen
    pipe = SeamPipeline(m2)
    f = scene.render(500)
    r = pipe.process(f)
    u, v = f.meta["truth"]["seam_uv_px"]
    assert r.roi2 is not None
    x, y, w, h = r.roi2
    assert x - 16 <= u <= x + w + 16 and y - 16 <= v <= y + h + 16
