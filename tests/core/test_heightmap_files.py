"""Height-map files: round trips, X3P against surfalize's reader/writer, and clear errors."""
from __future__ import annotations

import hashlib
import io
import warnings
import zipfile

import numpy as np
import pytest

from core.errors import InputError
from core.io.heightmap_files import read_heightmap, write_heightmap, x3p_bytes
from core.surface.heightmap import HeightMap


@pytest.fixture
def hm(rng):
    z = rng.standard_normal((30, 40)) * 0.01 + 2.0
    z[3, 4] = np.nan
    return HeightMap(z, 0.02, 0.03, 1.5, -2.0)


@pytest.mark.parametrize("suffix", [".npy", ".csv", ".x3p"])
def test_round_trip(tmp_path, hm, suffix):
    p = tmp_path / f"map{suffix}"
    write_heightmap(p, hm)
    r = read_heightmap(p)
    np.testing.assert_allclose(r.z_mm, hm.z_mm, rtol=0, atol=1e-12, equal_nan=True)
    assert (r.dx_mm, r.dy_mm, r.x0_mm, r.y0_mm) == pytest.approx((0.02, 0.03, 1.5, -2.0), abs=1e-12)


def test_x3p_structure_follows_iso_25178_72(tmp_path, hm):
    blob = x3p_bytes(hm)
    with zipfile.ZipFile(io.BytesIO(blob)) as zf:
        names = set(zf.namelist())
        assert {"main.xml", "bindata/data.bin", "md5checksum.hex"} <= names
        main = zf.read("main.xml")
        data = zf.read("bindata/data.bin")
        assert zf.read("md5checksum.hex").decode().split()[0] == hashlib.md5(main).hexdigest()
    text = main.decode()
    for tag in ("<Revision>ISO5436 - 2000</Revision>", "<FeatureType>SUR</FeatureType>", "<SizeX>40</SizeX>",
                "<SizeY>30</SizeY>", "<AxisType>I</AxisType>", "<PointDataLink>bindata/data.bin</PointDataLink>"):
        assert tag in text
    assert hashlib.md5(data).hexdigest().upper() in text
    vals = np.frombuffer(data, "<f8").reshape(30, 40)          # x fastest, metres
    np.testing.assert_allclose(vals, hm.z_mm * 1e-3, equal_nan=True)


def test_x3p_interoperates_with_surfalize(tmp_path, hm):
    from surfalize import Surface

    p = tmp_path / "ours.x3p"
    write_heightmap(p, hm)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = Surface.load(str(p))
        assert s.step_x == pytest.approx(20.0) and s.step_y == pytest.approx(30.0)
        np.testing.assert_allclose(np.asarray(s.data), hm.z_mm * 1e3, equal_nan=True)
        q = tmp_path / "theirs.x3p"
        Surface(np.nan_to_num(hm.z_mm) * 1e3, 20.0, 30.0).save(str(q))
    r = read_heightmap(q)
    np.testing.assert_allclose(r.z_mm, np.nan_to_num(hm.z_mm), atol=1e-12)
    assert r.dy_mm == 0.03


def test_not_an_x3p(tmp_path):
    p = tmp_path / "fake.x3p"
    p.write_text("hello")
    with pytest.raises(InputError, match="not an X3P file.*zip"):
        read_heightmap(p)
    q = tmp_path / "zip.x3p"
    with zipfile.ZipFile(q, "w") as zf:
        zf.writestr("readme.txt", "x")
    with pytest.raises(InputError, match="no main.xml"):
        read_heightmap(q)


def test_x3p_damage_and_profiles(tmp_path, hm):
    blob = x3p_bytes(hm)
    with zipfile.ZipFile(io.BytesIO(blob)) as zf:
        files = {n: zf.read(n) for n in zf.namelist()}
    # damaged point data
    bad = dict(files)
    bad["bindata/data.bin"] = files["bindata/data.bin"][:-8] + b"\0" * 8
    p = tmp_path / "bad.x3p"
    with zipfile.ZipFile(p, "w") as zf:
        for n, b in bad.items():
            zf.writestr(n, b)
    with pytest.raises(InputError, match="MD5"):
        read_heightmap(p)
    # a profile, not a surface
    prf = dict(files)
    prf["main.xml"] = files["main.xml"].replace(b"<FeatureType>SUR", b"<FeatureType>PRF")
    prf["md5checksum.hex"] = (hashlib.md5(prf["main.xml"]).hexdigest() + " *main.xml\n").encode()
    q = tmp_path / "prf.x3p"
    with zipfile.ZipFile(q, "w") as zf:
        for n, b in prf.items():
            zf.writestr(n, b)
    with pytest.raises(InputError, match="profile"):
        read_heightmap(q)


def test_spacing_rules(tmp_path, hm):
    p = tmp_path / "m.x3p"
    write_heightmap(p, hm)
    with pytest.raises(InputError, match="file says the spacing"):
        read_heightmap(p, spacing_mm=0.05)
    plain = tmp_path / "plain.csv"
    np.savetxt(plain, np.zeros((5, 6)), delimiter=",")
    with pytest.raises(InputError, match="--spacing-mm"):
        read_heightmap(plain)
    assert read_heightmap(plain, spacing_mm=0.1).dx_mm == 0.1
    with pytest.raises(InputError, match="positive"):
        read_heightmap(plain, spacing_mm=-1)
    npy = tmp_path / "m.npy"
    np.save(npy, np.zeros((5, 6)))
    with pytest.raises(InputError, match="spacing"):
        read_heightmap(npy)


def test_csv_errors(tmp_path):
    p = tmp_path / "ragged.csv"
    p.write_text("# dx_mm=0.1\n1,2,3\n1,2\n")
    with pytest.raises(InputError, match="different lengths"):
        read_heightmap(p)
    q = tmp_path / "text.csv"
    q.write_text("1,2,abc\n")
    with pytest.raises(InputError, match="line 1"):
        read_heightmap(q, spacing_mm=0.1)
    with pytest.raises(InputError, match="does not exist"):
        read_heightmap(tmp_path / "missing.npy")
