"""The SQLite session catalog: add / list / get / remove, upsert, schema versioning, threads."""
from __future__ import annotations

import sqlite3
import threading

import pytest

from core.errors import CompatibilityError, InputError
from core.io.catalog import SCHEMA_VERSION, Catalog, open_catalog


def test_add_list_get_remove(tmp_path):
    cat = open_catalog(tmp_path)
    assert (tmp_path / "catalog.sqlite").exists()
    assert len(cat) == 0
    r1 = tmp_path / "rec1"
    r1.mkdir()
    i1 = cat.add("recording", r1, created="2024-01-01T10:00:00+00:00", summary={"frames": 12, "fps": 25.0})
    i2 = cat.add("scan", tmp_path / "scan.ply", created="2024-02-01T10:00:00+00:00", summary={"points": 3})
    assert i1 != i2 and len(cat) == 2
    listed = cat.list()
    assert [s.id for s in listed] == [i2, i1]           # newest first
    assert [s.kind for s in cat.list("recording")] == ["recording"]
    s = cat.get(i1)
    assert s.path == str(r1.resolve()) and s.summary == {"frames": 12, "fps": 25.0} and s.exists
    assert cat.get(str(r1)).id == i1
    assert not cat.get(i2).exists                       # file never written
    assert cat.remove(i1) and not cat.remove(i1)
    assert r1.exists()                                  # the index entry went, the files stay
    assert cat.remove(tmp_path / "scan.ply")
    assert len(cat) == 0


def test_same_path_updates_entry(tmp_path):
    cat = Catalog(tmp_path / "c.sqlite")
    a = cat.add("recording", tmp_path / "r", summary={"frames": 1})
    b = cat.add("recording", tmp_path / "r", summary={"frames": 7})
    assert a == b and len(cat) == 1 and cat.get(a).summary["frames"] == 7


def test_persisted_and_real_sqlite(tmp_path):
    p = tmp_path / "c.sqlite"
    Catalog(p).add("recording", tmp_path / "r", summary={"k": [1, 2]})
    db = sqlite3.connect(p)
    assert db.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()[0] == str(SCHEMA_VERSION)
    kind, summary = db.execute("SELECT kind, summary FROM sessions").fetchone()
    db.close()
    assert kind == "recording" and '"k": [1, 2]' in summary
    assert Catalog(p).list()[0].summary == {"k": [1, 2]}


def test_newer_schema_is_refused(tmp_path):
    p = tmp_path / "c.sqlite"
    Catalog(p)
    db = sqlite3.connect(p)
    with db:
        db.execute("UPDATE meta SET value='99' WHERE key='schema_version'")
    db.close()
    with pytest.raises(CompatibilityError, match="newer Weldscope"):
        Catalog(p)


def test_damaged_file_gives_technician_message(tmp_path):
    p = tmp_path / "c.sqlite"
    p.write_bytes(b"this is not a database" * 100)
    with pytest.raises(InputError, match="damaged"):
        Catalog(p)


def test_usable_from_threads(tmp_path):
    cat = Catalog(tmp_path / "c.sqlite")
    errors = []

    def worker(k):
        try:
            for j in range(10):
                cat.add("recording", tmp_path / f"r{k}_{j}")
        except Exception as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert not errors and len(cat) == 40
