"""Listing stored sessions for the Review workspace (no Qt: runs in a worker thread).

Sources of sessions:
- every recording folder (a folder with ``manifest.json``) directly under ``<data_dir>/recordings``;
- every scan session folder (manifest format "weldscope-scan", ``core.io.scan_session``) directly
  under ``<data_dir>/scans``;
- every entry of the SQLite catalog (``core.io.catalog``), wherever its path is.
Both are merged by absolute path. The list reads only manifests and catalog rows (fast);
``session_details`` does the full ``describe()`` (which checks every frame) for one session.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from core.io.catalog import Catalog


@dataclass
class SessionRow:
    """One line of the Review list."""

    path: str
    kind: str = "recording"
    created: str = ""
    source: str = ""
    frames: int | None = None
    duration_s: float | None = None
    closed: bool | None = None
    indexed: bool = False
    catalog_id: int | None = None
    exists: bool = True
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return Path(self.path).name

    @property
    def status(self) -> str:
        if not self.exists:
            return "missing"
        if self.closed is False:
            return "not closed"
        return "indexed" if self.indexed else "on disk"

    @property
    def summary_text(self) -> str:
        """One line for the list: scans' "Sa 12.3 um, graded rough, 120 mm" (from the catalog or manifest)."""
        return str(self.summary.get("text") or "")


def _index_duration(folder: Path) -> float | None:
    """Duration (s) from index.jsonl's first and last complete lines, reading only the file's
    head and tail (a line holds one frame's metadata); None when unreadable."""
    p = folder / "index.jsonl"
    try:
        size = p.stat().st_size
        with open(p, "rb") as fh:
            head = fh.readline()
            fh.seek(max(0, size - (1 << 20)))
            tail = fh.read()
    except OSError:
        return None
    lines = [ln for ln in tail.split(b"\n")[:-1] if ln.strip()]   # the part after the last newline is incomplete
    try:
        t0 = float(json.loads(head)["t_s"])
        t1 = float(json.loads(lines[-1])["t_s"]) if lines else t0
    except (ValueError, KeyError, IndexError, TypeError):
        return None
    return max(0.0, t1 - t0)


def _manifest_row(folder: Path) -> SessionRow | None:
    try:
        m = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return SessionRow(path=str(folder.resolve()), created="", source="(damaged manifest)", closed=False)
    if not isinstance(m, dict) or m.get("format") != "weldscope-recording":
        return None
    duration = _index_duration(folder)
    return SessionRow(path=str(folder.resolve()), created=str(m.get("created") or ""), source=str(m.get("source") or ""),
                      frames=m.get("frame_count"), closed=bool(m.get("closed")), duration_s=duration)


def _scan_row(folder: Path) -> SessionRow | None:
    """A scan session folder's row from its manifest (None when it is not a scan session)."""
    from core.io.scan_session import FORMAT

    try:
        m = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return SessionRow(path=str(folder.resolve()), kind="scan", source="(damaged manifest)",
                          summary={"text": "manifest.json is damaged"})
    if not isinstance(m, dict) or m.get("format") != FORMAT:
        return None
    counts = m.get("counts") or {}
    return SessionRow(path=str(folder.resolve()), kind="scan", created=str(m.get("created") or ""),
                      source=str(m.get("source") or ""),
                      summary={"text": str(m.get("summary") or ""), "points": counts.get("points"),
                               "frame": m.get("frame")})


def list_sessions(recordings_dir: str | Path, catalog_path: str | Path | None,
                  scans_dir: str | Path | None = None) -> list[SessionRow]:
    """All sessions, newest first (``scans_dir``: also the scan sessions folder, e.g. ``<data_dir>/scans``)."""
    rows: dict[str, SessionRow] = {}
    rdir = Path(recordings_dir)
    if rdir.is_dir():
        for sub in sorted(rdir.iterdir()):
            if sub.is_dir() and (sub / "manifest.json").exists():
                r = _manifest_row(sub)
                if r is not None:
                    rows[r.path] = r
    if scans_dir is not None and Path(scans_dir).is_dir():
        for sub in sorted(Path(scans_dir).iterdir()):
            if sub.is_dir() and (sub / "manifest.json").exists():
                r = _scan_row(sub)
                if r is not None:
                    rows[r.path] = r
    if catalog_path is not None and Path(catalog_path).exists():
        for s in Catalog(catalog_path).list():
            r = rows.get(s.path)
            summ = s.summary or {}
            if r is None:
                r = SessionRow(path=s.path, kind=s.kind, created=s.created, exists=s.exists)
                if s.exists and (Path(s.path) / "manifest.json").exists():
                    m = _scan_row(Path(s.path)) if s.kind == "scan" else _manifest_row(Path(s.path))
                    if m is not None:
                        r.closed, r.source, r.summary = m.closed, m.source, m.summary
                rows[s.path] = r
            r.kind, r.indexed, r.catalog_id = s.kind, True, s.id
            # the scan's own manifest (the file on disk) wins over the catalog's copy of its summary
            r.summary = {**summ, **{k: v for k, v in r.summary.items() if v not in (None, "")}}
            r.created = r.created or s.created
            r.source = r.source or str(summ.get("source") or "")
            if summ.get("frames") is not None:
                r.frames = summ.get("frames")
            if summ.get("duration_s") is not None:
                r.duration_s = float(summ["duration_s"])
    return sorted(rows.values(), key=lambda r: (r.created, r.path), reverse=True)


def session_details(path: str | Path) -> dict[str, Any]:
    """``describe()`` of a recording plus its first frame (``"thumbnail"``: ndarray or None)."""
    from core.io.recording import describe, open_recording

    info = describe(path)
    thumb: np.ndarray | None = None
    if info.get("frames"):
        rec = open_recording(path)
        thumb = rec.frame(0).image
    info["thumbnail"] = thumb
    return info
