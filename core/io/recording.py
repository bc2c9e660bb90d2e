"""Recording format v1: a folder of lossless frames with per-frame metadata.

Layout (see docs/recording-format.md)::

    REC/
      manifest.json        versioned header, rewritten atomically at open and at close
      index.jsonl          one JSON line per complete frame, appended after its image files
      frames/000000.png    lossless PNG (grey or BGR, 8 or 16 bit); stereo adds 000000_R.png
      events/STREAM.jsonl  optional side streams (e.g. every frame sent on the serial link)

Writing is append-only: image files first, then the frame's index line, whose CRC-32 of the
image bytes makes the line the commit point. ``os.fsync`` runs on the index and the new
images at least every ``sync_every_s`` seconds, so killing the process at any moment leaves a
recording that replays up to its last complete frame; the reader reports how many frames were
recovered and what was dropped.
"""
from __future__ import annotations

import json
import os
import time
import zlib
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterator

import cv2
import numpy as np

from core.errors import InputError
from core.frame import Frame
from core.io.atomic import _json_default, write_json_atomic

FORMAT_NAME = "weldscope-recording"
SCHEMA_VERSION = 1


def _encode_png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise InputError(f"could not encode a {img.shape} {img.dtype} frame as PNG")
    return buf.tobytes()


class RecordingWriter:
    """Append frames to a new recording folder.

    Args:
        folder: the recording folder; must not exist or be empty (a recording is never overwritten).
        source_name: name of the source (e.g. "sim:cell", "camera:0").
        settings: source settings kept in the manifest (exposure, scene options, ...).
        sync_every_s: fsync period in seconds (0 = after every frame).
        exclude_meta: metadata keys not to store (results a pipeline derived from the image and
            recomputes on replay, e.g. the live laser profile), so recordings hold what the
            source delivered.
    """

    def __init__(self, folder: str | os.PathLike, source_name: str, settings: dict | None = None,
                 sync_every_s: float = 0.5, exclude_meta: tuple[str, ...] = ()) -> None:
        self.folder = Path(folder)
        if self.folder.exists() and any(self.folder.iterdir()):
            raise InputError(f"Recording folder {self.folder} already exists and is not empty; choose a new folder "
                             "(recordings are never overwritten).")
        (self.folder / "frames").mkdir(parents=True, exist_ok=True)
        self.source_name = source_name
        self.settings = dict(settings or {})
        self.sync_every_s = sync_every_s
        self.exclude_meta = tuple(exclude_meta)
        self.count = 0
        self._pending: list[Path] = []
        self._last_sync = time.monotonic()
        self._events: dict[str, Any] = {}
        self._image_info: dict | None = None
        self.manifest: dict[str, Any] = {
            "format": FORMAT_NAME,
            "schema_version": SCHEMA_VERSION,
            "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "source": source_name,
            "settings": self.settings,
            "stereo": False,
            "image": None,
            "frame_count": None,
            "closed": False,
        }
        write_json_atomic(self.folder / "manifest.json", self.manifest)
        self._index = open(self.folder / "index.jsonl", "ab", buffering=0)
        self.closed = False

    def _write_file(self, path: Path, data: bytes) -> None:
        with open(path, "wb") as fh:
            fh.write(data)
        self._pending.append(path)

    def append(self, frame: Frame) -> None:
        """Write one frame (images, then its index line)."""
        if self.closed:
            raise InputError("this recording is closed")
        img = np.ascontiguousarray(frame.image)
        if self._image_info is None:
            self._image_info = {"width": int(img.shape[1]), "height": int(img.shape[0]),
                                "channels": int(1 if img.ndim == 2 else img.shape[2]), "dtype": str(img.dtype)}
            self.manifest["image"] = self._image_info
            self.manifest["stereo"] = frame.right is not None
            write_json_atomic(self.folder / "manifest.json", self.manifest)
        n = self.count
        files = []
        for suffix, im in (("", img), ("_R", frame.right)):
            if im is None:
                continue
            data = _encode_png(np.ascontiguousarray(im))
            name = f"frames/{n:06d}{suffix}.png"
            self._write_file(self.folder / name, data)
            files.append({"name": name, "bytes": len(data), "crc32": zlib.crc32(data)})
        meta = {k: v for k, v in frame.meta.items() if k not in self.exclude_meta} if self.exclude_meta else frame.meta
        line = json.dumps({"index": n, "source_index": int(frame.index), "t_s": float(frame.t_s),
                           "files": files, "meta": meta}, default=_json_default)
        self._index.write((line + "\n").encode("utf-8"))
        self.count += 1
        self._maybe_sync()

    def append_event(self, stream: str, record: dict) -> None:
        """Append a record to the side stream ``events/STREAM.jsonl`` (e.g. each sent offset)."""
        fh = self._events.get(stream)
        if fh is None:
            (self.folder / "events").mkdir(exist_ok=True)
            fh = self._events[stream] = open(self.folder / "events" / f"{stream}.jsonl", "ab", buffering=0)
        fh.write((json.dumps(record, default=_json_default) + "\n").encode("utf-8"))
        self._maybe_sync()

    def _maybe_sync(self, force: bool = False) -> None:
        if not force and time.monotonic() - self._last_sync < self.sync_every_s:
            return
        for p in self._pending:
            try:
                fd = os.open(p, os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
            except OSError:
                pass
        self._pending.clear()
        os.fsync(self._index.fileno())
        for fh in self._events.values():
            os.fsync(fh.fileno())
        self._last_sync = time.monotonic()

    def close(self) -> None:
        """Flush everything and mark the manifest complete."""
        if self.closed:
            return
        self._maybe_sync(force=True)
        self._index.close()
        for fh in self._events.values():
            fh.close()
        self.manifest["frame_count"] = self.count
        self.manifest["closed"] = True
        write_json_atomic(self.folder / "manifest.json", self.manifest)
        self.closed = True

    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class FrameEntry:
    index: int
    source_index: int
    t_s: float
    files: list[dict]
    meta: dict


@dataclass
class Recording:
    """A recording opened for reading. ``warnings`` says what was recovered or dropped."""

    folder: Path
    manifest: dict
    entries: list[FrameEntry]
    warnings: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.entries)

    def frame(self, i: int) -> Frame:
        e = self.entries[i]
        imgs = []
        for f in e.files:
            data = (self.folder / f["name"]).read_bytes()
            img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
            if img is None:
                raise InputError(f"frame {i} of recording {self.folder}: {f['name']} is not a readable PNG")
            imgs.append(img)
        return Frame(index=e.index, t_s=e.t_s, image=imgs[0], right=imgs[1] if len(imgs) > 1 else None,
                     meta=dict(e.meta))

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self.frame(i)

    def events(self, stream: str) -> list[dict]:
        p = self.folder / "events" / f"{stream}.jsonl"
        if not p.exists():
            return []
        out = []
        for line in p.read_bytes().split(b"\n"):
            try:
                out.append(json.loads(line))
            except ValueError:
                continue
        return out

    @property
    def duration_s(self) -> float:
        return self.entries[-1].t_s - self.entries[0].t_s if len(self.entries) > 1 else 0.0


def open_recording(folder: str | os.PathLike) -> Recording:
    """Open a recording, keeping every complete frame; raises InputError if it is not one."""
    folder = Path(folder)
    mpath = folder / "manifest.json"
    if not folder.is_dir():
        raise InputError(f"{folder} is not a folder; a recording is a folder with manifest.json.")
    if not mpath.exists():
        raise InputError(f"{folder} is not a Weldscope recording (no manifest.json).")
    try:
        manifest = json.loads(mpath.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise InputError(f"{mpath} is damaged ({exc}).") from exc
    if manifest.get("format") != FORMAT_NAME:
        raise InputError(f"{folder} is not a Weldscope recording (format {manifest.get('format')!r}).")
    if int(manifest.get("schema_version", 0)) > SCHEMA_VERSION:
        raise InputError(f"{folder} was written by a newer Weldscope (recording schema "
                         f"{manifest['schema_version']}, this version reads {SCHEMA_VERSION}); update Weldscope.")
    warnings: list[str] = []
    entries: list[FrameEntry] = []
    raw = (folder / "index.jsonl").read_bytes() if (folder / "index.jsonl").exists() else b""
    lines = raw.split(b"\n")
    incomplete_tail = bool(lines and lines[-1].strip())
    dropped = 0
    for k, line in enumerate(lines):
        if not line.strip():
            continue
        if k == len(lines) - 1:  # no trailing newline: the writer died mid-line
            dropped += 1
            continue
        try:
            d = json.loads(line)
        except ValueError:
            dropped += 1
            continue
        ok = True
        for f in d.get("files", []):
            p = folder / f["name"]
            try:
                data = p.read_bytes()
            except OSError:
                ok = False
                break
            if len(data) != f["bytes"] or zlib.crc32(data) != f["crc32"]:
                ok = False
                break
        if not ok:
            dropped += 1
            continue
        entries.append(FrameEntry(d["index"], d.get("source_index", d["index"]), float(d["t_s"]),
                                  d["files"], d.get("meta", {})))
    gaps = [b.index for a, b in zip(entries, entries[1:]) if b.index != a.index + 1]
    if gaps:
        warnings.append(f"{len(gaps)} gap(s) in the frame sequence (first before frame {gaps[0]}): "
                        "some frames in the middle were damaged and are skipped.")
    expected = manifest.get("frame_count")
    if not manifest.get("closed"):
        warnings.append(f"The recording was not closed properly (the program stopped while recording); "
                        f"recovered {len(entries)} complete frames"
                        + (f", dropped {dropped} incomplete" if dropped else "") + ".")
    elif dropped or gaps or (expected is not None and expected != len(entries)):
        warnings.append(f"Recovered {len(entries)} of {expected} frames; {dropped} were damaged or incomplete.")
    if incomplete_tail and not warnings:
        warnings.append("The last frame was incomplete and was dropped.")
    return Recording(folder, manifest, entries, warnings)


def describe(folder: str | os.PathLike) -> dict:
    """Summary of a recording for ``weldscope info`` and the Review workspace."""
    rec = open_recording(folder)
    if len(rec) == 0 and not any("no complete frame" in w for w in rec.warnings):
        rec.warnings.append("The recording holds no complete frame.")
    fps = (len(rec) - 1) / rec.duration_s if rec.duration_s > 0 else None
    streams = sorted(p.stem for p in (rec.folder / "events").glob("*.jsonl")) if (rec.folder / "events").exists() else []
    return {
        "folder": str(rec.folder),
        "format": rec.manifest.get("format"),
        "schema_version": rec.manifest.get("schema_version"),
        "created": rec.manifest.get("created"),
        "source": rec.manifest.get("source"),
        "settings": rec.manifest.get("settings", {}),
        "stereo": rec.manifest.get("stereo"),
        "image": rec.manifest.get("image"),
        "frames": len(rec),
        "duration_s": round(rec.duration_s, 6),
        "fps": round(fps, 3) if fps else None,
        "closed": bool(rec.manifest.get("closed")),
        "event_streams": streams,
        "warnings": rec.warnings,
    }
