"""``weldscope review import | list | show`` on simulated specimens (grade = the specimen's label)."""
from __future__ import annotations

import json

import pytest

from app.cli import main
from core.io.catalog import open_catalog
from core.io.heightmap_files import write_heightmap
from core.sim.specimens import comparison_specimen


def test_import_list_show(env, capsys):
    sim = comparison_specimen("Ra100", size_mm=(10.0, 20.0), spacing_mm=0.05, seed=7)
    assert sim.heightmap.meta["label"] == "rough"
    write_heightmap(env / "spec.csv", sim.heightmap)
    out = env / "data" / "scans" / "spec"
    assert main(["review", "import", str(env / "spec.csv"), "--out", str(out), "--json"]) == 0
    imp = json.loads(capsys.readouterr().out)
    assert imp["indexed"] and imp["report"]["grade"] == "rough" and imp["manifest"]["format"] == "weldscope-scan"
    assert imp["summary"].startswith("Sa 99.") or imp["summary"].startswith("Sa 100.")
    assert open_catalog(env / "data").get(out).kind == "scan"

    # a second scan, indexed but stored outside the data folder, and a plain text listing
    sim2 = comparison_specimen("Ra6.3", size_mm=(10.0, 20.0), spacing_mm=0.05, seed=7)
    np_path = env / "smooth.npy"
    write_heightmap(np_path, sim2.heightmap)
    assert main(["review", "import", str(np_path), "--out", str(env / "elsewhere" / "smooth")]) == 0
    assert "graded smooth" in capsys.readouterr().out

    assert main(["review", "list", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    by_path = {r["path"]: r for r in rows}
    assert set(by_path) == {str(out.resolve()), str((env / "elsewhere" / "smooth").resolve())}
    r = by_path[str(out.resolve())]
    assert r["kind"] == "scan" and r["status"] == "indexed" and r["summary"] == imp["summary"]
    assert main(["review", "list"]) == 0
    text = capsys.readouterr().out
    assert "2 sessions" in text and "graded rough" in text and "graded smooth" in text

    assert main(["review", "show", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["problems"] == [] and d["report"]["figures"]["Sa_um"] == imp["report"]["figures"]["Sa_um"]
    assert d["manifest"]["counts"]["heightmap_rows"] == 400 and len(d["report"]["segments"]) == 4
    assert main(["review", "show", str(out)]) == 0
    text = capsys.readouterr().out
    assert "grade         rough (roughest of 4 segments)" in text and "DTC F_crs" in text


def test_errors(env, capsys):
    sim = comparison_specimen("Ra25", size_mm=(10.0, 20.0), spacing_mm=0.05, seed=7)
    write_heightmap(env / "spec.x3p", sim.heightmap)
    out = env / "scan"
    assert main(["review", "import", str(env / "spec.x3p"), "--out", str(out), "--no-index"]) == 0
    capsys.readouterr()
    assert not (env / "data" / "catalog.sqlite").exists() or open_catalog(env / "data").get(out) is None
    # a non-empty target folder is refused (exit 2, message says what to do)
    assert main(["review", "import", str(env / "spec.x3p"), "--out", str(out)]) == 2
    assert "choose a new folder" in capsys.readouterr().err
    # a damaged part: show still prints what it can, and exits 1
    (out / "report.json").write_text("{", encoding="utf-8")
    assert main(["review", "show", str(out)]) == 1
    cap = capsys.readouterr()
    assert "report.json is damaged" in cap.err and "Still shown" in cap.err and "not analysed" in cap.out
    # not a scan session at all
    assert main(["review", "show", str(env)]) == 2
    assert "not a Weldscope scan session" in capsys.readouterr().err
