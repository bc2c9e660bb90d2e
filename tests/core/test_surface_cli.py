"""``weldscope roughness``: the exact JSON keys, values equal to the library's, clear errors."""
from __future__ import annotations

import json

import numpy as np
import pytest

from app.cli import main
from core.io.heightmap_files import write_heightmap
from core.sim.specimens import comparison_specimen
from core.surface.analysis import analyse_map

KEYS = {"Sa_um", "Sq_um", "Sz_um", "Sp_um", "Sv_um", "Ssk", "Sku", "Sdq", "Sdr_percent", "dtc", "tamura"}


@pytest.fixture(scope="module")
def spec():
    return comparison_specimen("Ra25", size_mm=(6.0, 6.0), spacing_mm=0.02, seed=8)


@pytest.mark.parametrize("suffix", [".x3p", ".npy", ".csv"])
def test_json_keys_and_values(tmp_path, capsys, spec, suffix):
    p = tmp_path / f"m{suffix}"
    write_heightmap(p, spec.heightmap)
    assert main(["roughness", str(p), "--json"]) == 0
    out = capsys.readouterr()
    d = json.loads(out.out)
    assert set(d) == KEYS | {"warnings"}
    assert d["warnings"] == [] and "warning" not in out.err     # a sane map in mm: no warning
    ref = analyse_map(spec.heightmap).as_json()
    for k in KEYS:
        assert d[k] == pytest.approx(ref[k], rel=1e-9)
    assert d["Sa_um"] == pytest.approx(25.0, rel=0.1)   # the specimen's nominal Sa


def test_plain_csv_needs_spacing(tmp_path, capsys, spec):
    p = tmp_path / "plain.csv"
    np.savetxt(p, spec.heightmap.z_mm, delimiter=",")
    assert main(["roughness", str(p), "--json"]) == 2
    assert "--spacing-mm" in capsys.readouterr().err
    assert main(["roughness", str(p), "--spacing-mm", "0.02", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["Sa_um"] == pytest.approx(25.0, rel=0.1)
    assert main(["roughness", str(p), "--spacing-mm", "20"]) == 2          # um typed as mm
    assert "Is the spacing in mm" in capsys.readouterr().err


def test_nan_map_and_fake_x3p(tmp_path, capsys, spec):
    from core.surface.heightmap import HeightMap

    z = spec.heightmap.z_mm.copy()
    z[5:8, 5:8] = np.nan
    p = tmp_path / "holes.npy"
    write_heightmap(p, HeightMap(z, 0.02, 0.02))
    assert main(["roughness", str(p)]) == 2
    err = capsys.readouterr().err
    assert "9 missing points" in err and "holes.npy" in err
    f = tmp_path / "fake.x3p"
    f.write_bytes(b"not a zip")
    assert main(["roughness", str(f)]) == 2
    assert "not an X3P file" in capsys.readouterr().err


def test_cutoff_flag(tmp_path, capsys, spec):
    p = tmp_path / "m.x3p"
    write_heightmap(p, spec.heightmap)
    main(["roughness", str(p), "--json", "--cutoff-mm", "0.25"])
    short = json.loads(capsys.readouterr().out)["Sa_um"]
    main(["roughness", str(p), "--json"])
    long_ = json.loads(capsys.readouterr().out)["Sa_um"]
    assert short < long_     # a shorter cut-off leaves less in the roughness surface


def test_unit_and_degenerate_map_warnings(tmp_path, capsys, spec):
    """Heights in um (or nm) read as mm, and a flat map, are flagged; undefined figures are null, not 0."""
    from core.surface.heightmap import HeightMap

    um = tmp_path / "um.npy"                       # the same specimen written in um (heights x 1000)
    write_heightmap(um, HeightMap(spec.heightmap.z_mm * 1e3, 0.02, 0.02))
    assert main(["roughness", str(um), "--json"]) == 0
    out = capsys.readouterr()
    d = json.loads(out.out)
    assert d["Sa_um"] == pytest.approx(25.0e3, rel=0.1)           # what the file says, in "mm"
    w = " ".join(d["warnings"])
    assert "look like um or nm rather than mm" in w and "Sa would be" in w and "Sdq" in w
    assert "warning: " in out.err and "um.npy" in out.err
    counts = tmp_path / "counts.npy"               # integer um counts, as an instrument may export
    write_heightmap(counts, HeightMap(np.round(spec.heightmap.z_mm * 1e3), 0.02, 0.02))
    main(["roughness", str(counts), "--json"])
    assert "whole number" in " ".join(json.loads(capsys.readouterr().out)["warnings"])
    metres = tmp_path / "m.npy"                    # heights in metres: Sa 0.025 nm
    write_heightmap(metres, HeightMap(spec.heightmap.z_mm * 1e-6, 0.02, 0.02))
    main(["roughness", str(metres), "--json"])
    assert "metres" in " ".join(json.loads(capsys.readouterr().out)["warnings"])

    flat = tmp_path / "flat.npy"                   # a constant map (offset and tilt only)
    yy, xx = np.mgrid[0:150, 0:150] * 0.02
    write_heightmap(flat, HeightMap(2.0 + 0.01 * xx - 0.02 * yy, 0.02, 0.02))
    assert main(["roughness", str(flat), "--json"]) == 0
    out = capsys.readouterr()
    d = json.loads(out.out)
    assert d["Sa_um"] == pytest.approx(0.0, abs=1e-6) and d["Sv_um"] >= 0.0
    assert d["Ssk"] is None and d["Sku"] is None and d["dtc"] is None and d["tamura"] is None
    assert "flat" in d["warnings"][0] and "undefined" in d["warnings"][0] and "flat" in out.err
    assert main(["roughness", str(flat)]) == 0
    text = capsys.readouterr().out
    assert "Sku" in text and "undefined" in text and "0.0000" not in text.split("Sku")[1].splitlines()[0]
