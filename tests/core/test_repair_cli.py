"""``weldscope repair``: CSV in, CSV out with the repaired column; the filled values are the library's."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from app.cli import main
from core.sim.specimens import lap_weld_scan


@pytest.fixture(scope="module")
def scan():
    return lap_weld_scan(n_profiles=12, loss_target=0.3, seed=21)


def _write(path, sc):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["profile", "x_mm", "z_mm", "intensity"])
        for p in range(sc.z_mm.shape[0]):
            for i, x in enumerate(sc.x_mm):
                z = sc.z_mm[p, i]
                inten = "" if sc.saturated[p, i] else repr(float(sc.intensity[p, i]))
                w.writerow([f"p{p}", repr(float(x)), "" if not np.isfinite(z) else repr(float(z)), inten])


@pytest.mark.parametrize("method", ["model", "mmo"])
def test_repair_csv(tmp_path, capsys, scan, method):
    src, out = tmp_path / "profiles.csv", tmp_path / "repaired.csv"
    _write(src, scan)
    assert main(["repair", str(src), "--out", str(out), "--method", method, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    rows = list(csv.DictReader(open(out)))
    assert list(rows[0].keys()) == ["profile", "x_mm", "z_mm", "intensity", "repaired"]
    assert len(rows) == scan.z_mm.size
    truth = scan.truth.z_mm.ravel()
    rep = np.array([r["repaired"] for r in rows])
    zc = np.array([float(r["z_mm"]) if r["z_mm"] else np.nan for r in rows])
    meas = np.isfinite(scan.z_mm.ravel())
    assert set(rep[meas]) == {"0"}
    np.testing.assert_allclose(zc[meas], scan.z_mm.ravel()[meas], atol=1e-6)
    filled = rep == "1"
    assert np.all(np.isfinite(zc[filled])) and np.all(np.isnan(zc[rep == ""]))
    assert summary["repaired"] == int(filled.sum())
    assert np.abs(zc[filled] - truth[filled]).mean() < 0.2
    if method == "model":
        assert summary["proportion"] > 0.5


def test_repair_csv_errors(tmp_path, capsys):
    p = tmp_path / "bad.csv"
    p.write_text("profile,x,z\n1,2,3\n")
    assert main(["repair", str(p), "--out", str(tmp_path / "o.csv")]) == 2
    assert "lacks the column" in capsys.readouterr().err
    q = tmp_path / "bad2.csv"
    q.write_text("profile,x_mm,z_mm,intensity\n0,abc,1,1\n")
    assert main(["repair", str(q), "--out", str(tmp_path / "o.csv")]) == 2
    assert "line 2" in capsys.readouterr().err


def test_rows_with_the_wrong_field_count_are_errors(tmp_path, capsys):
    """A truncated last row ("1,-0.3") must not pass for a lost point; an extra field neither."""
    good = "profile,x_mm,z_mm,intensity\n0,-0.2,1.0,1.0\n0,-0.1,,1.0\n\n0,0.0,1.0,1.0\n"
    out = tmp_path / "o.csv"
    for tail, line in (("1,-0.3", 6), ("1,-0.3,1.0,1.0,7\n", 6)):
        p = tmp_path / "t.csv"
        p.write_text(good + tail)
        assert main(["repair", str(p), "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert f"t.csv, line {line}:" in err and "header has 4" in err, err
        assert not out.exists()
    p = tmp_path / "inf.csv"
    p.write_text("profile,x_mm,z_mm,intensity\n0,0,1,1\n0,0.1,inf,1\n")
    assert main(["repair", str(p), "--out", str(out)]) == 2
    assert "line 3: z_mm is 'inf'" in capsys.readouterr().err
    # the same rows complete (the blank line skipped, an empty z kept as a lost point) are accepted
    p = tmp_path / "ok.csv"
    p.write_text(good + "1,-0.3,,\n")
    assert main(["repair", str(p), "--out", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["points"] == 4
    assert [r["repaired"] for r in csv.DictReader(open(out))] == ["0", "", "0", ""]
