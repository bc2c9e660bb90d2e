"""``weldscope pool``: reconstruct the weld-pool surface from one synchronised stereo pair.

    weldscope pool --calibration preset.json --left L.png --right R.png --out surface.ply \\
                   [--points-out xyz.csv] [--limit NAME=LO:HI ...] [--json]

Writes the surface mesh (PLY, world mm) and optionally the triangulated points (CSV
``x_mm,y_mm,z_mm``). With ``--json`` prints ``{"matches", "inliers", "inlier_rate", "points",
"depth_mm", "width_mm", "length_mm", "seconds", "warnings"}`` (docs/weld-pool.md); every
warning is also printed on stderr. The calibration is a preset (dot-matrix) stereo calibration
(``weldscope calibrate preset-stereo``); a classical stereo calibration file is accepted too.
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from core.errors import InputError


def register(subparsers) -> None:
    from core.stereo.plausibility import PoolLimits

    lim = PoolLimits()
    p = subparsers.add_parser(
        "pool", help="Reconstruct the weld-pool surface from a stereo pair (PLY mesh + JSON summary).",
        description="Reconstruct the 3-D weld-pool surface from one synchronised left/right image pair "
                    "through a preset (dot-matrix) stereo calibration (paper 002).")
    p.add_argument("--calibration", required=True, help="preset stereo calibration JSON (or classical stereo)")
    p.add_argument("--left", required=True, help="left image (PNG/JPEG/TIFF, colour)")
    p.add_argument("--right", required=True, help="right image, same size, same instant")
    p.add_argument("--out", required=True, help="surface mesh to write (.ply, world mm)")
    p.add_argument("--points-out", help="CSV of the triangulated points: x_mm,y_mm,z_mm")
    p.add_argument("--limit", action="append", default=[], metavar="NAME=LO:HI",
                   help="plausible range of a GMAW pool; outside it the result gets a warning. NAME: "
                        + ", ".join(f"{n} (default {_fmt_range(getattr(lim, n))})" for n in lim.names())
                        + "; an empty side is unbounded, e.g. depth_to_width=:0.4")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def _fmt_range(r) -> str:
    lo, hi = r
    return f"{'' if lo is None else f'{lo:g}'}:{'' if hi is None else f'{hi:g}'}"


def _quiet_imread(path: Path) -> tuple[np.ndarray | None, str]:
    """cv2.imread with the decoders' own complaints kept off the terminal: OpenCV's log is
    silenced and stderr (where libpng prints "libpng error: ...") is captured for the duration
    of the call. Returns (image or None, the decoders' messages)."""
    import cv2

    try:
        level = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    except AttributeError:  # pragma: no cover - builds without the logging module
        level = None
    captured = ""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):       # no usable file descriptor 2: read without capturing
        saved = None
    try:
        if saved is None:
            return cv2.imread(str(path), cv2.IMREAD_UNCHANGED), ""
        with tempfile.TemporaryFile(mode="w+b") as tmp:
            os.dup2(tmp.fileno(), 2)
            try:
                img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            finally:
                os.dup2(saved, 2)
                os.close(saved)
            tmp.seek(0)
            captured = tmp.read().decode("utf-8", "replace")
        # anything else another thread printed meanwhile goes back to stderr
        other = [ln for ln in captured.splitlines(keepends=True)
                 if not ln.lstrip().lower().startswith(("libpng", "[ warn:", "[error:", "[ info:"))]
        if other:
            sys.stderr.write("".join(other))
        return img, captured
    finally:
        if level is not None:
            cv2.utils.logging.setLogLevel(level)


def _decoder_reason(captured: str) -> str:
    """The decoder's own reason, in short ("Read Error", "IHDR: CRC error"), or ""."""
    for line in captured.splitlines():
        line = line.strip()
        if line.lower().startswith("libpng error:"):
            return line.split(":", 1)[1].strip()
    return ""


def read_image(path: str | Path, what: str) -> np.ndarray:
    """Read an image file (8- or 16-bit, grey or colour) as loaded by OpenCV (BGR). Raises
    InputError with a plain message; the decoders' raw messages are not printed."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"The {what} {path} does not exist.")
    if path.is_dir():
        raise InputError(f"The {what} {path} is a folder; give an image file (PNG, JPEG, TIFF or BMP).")
    img, captured = _quiet_imread(path)
    if img is None:
        reason = _decoder_reason(captured)
        size = path.stat().st_size
        detail = (f" (the decoder says: {reason}; the file is damaged or truncated)" if reason
                  else " (empty file)" if size == 0 else " (the file is damaged, truncated or not an image)")
        raise InputError(f"The {what} {path} cannot be read as an image{detail}. PNG, JPEG, TIFF or BMP expected; "
                         "export the image again.")
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    return img


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def check_outputs(out: Path, points_out: Path | None, inputs: dict[str, str]) -> None:
    """Refuse outputs that would overwrite each other or an input (InputError)."""
    if points_out is not None and _same_file(out, points_out):
        raise InputError(f"--out and --points-out both name {out}: the points would overwrite the surface. "
                         "Give two different files (e.g. surface.ply and xyz.csv).")
    for opt, path in (("--out", out), ("--points-out", points_out)):
        if path is None:
            continue
        for name, src in inputs.items():
            if _same_file(path, Path(src)):
                raise InputError(f"{opt} {path} is the {name} file: writing it would destroy the input. "
                                 "Give another output file name.")


def run(args) -> int:
    from app.commands.stereo_triangulate import load_stereo_calibration
    from core.stereo.pipeline import PoolConfig, PoolReconstructor
    from core.stereo.plausibility import PoolLimits
    from core.stereo.pool_files import write_points_csv, write_surface_ply
    from core.stereo.triangulate import triangulator_for

    out = Path(args.out)
    if out.suffix.lower() != ".ply":
        raise InputError(f"--out {out}: the surface is written as a PLY mesh; give a file name ending in .ply.")
    points_out = Path(args.points_out) if args.points_out else None
    check_outputs(out, points_out, {"calibration": args.calibration, "left image": args.left,
                                    "right image": args.right})
    limits = PoolLimits()
    for text in args.limit or []:
        try:
            limits = limits.with_limit(text)
        except ValueError as exc:
            raise InputError(f"--limit {exc}.") from None
    cal = load_stereo_calibration(args.calibration)
    left = read_image(args.left, "left image")
    right = read_image(args.right, "right image")
    rec = PoolReconstructor(triangulator_for(cal, str(args.calibration)), PoolConfig(limits=limits))
    try:
        t0 = time.perf_counter()
        res = rec.reconstruct(left, right, names=(f"left image {args.left}", f"right image {args.right}"))
        wall = time.perf_counter() - t0
    finally:
        rec.close()
    write_surface_ply(out, res.surface, comments=(
        f"left {Path(args.left).name} right {Path(args.right).name} calibration {Path(args.calibration).name}",
        f"depth_mm {res.depth_mm:.4f} width_mm {res.width_mm:.4f} length_mm {res.length_mm:.4f}",
        f"centre_mm {' '.join(f'{v:.4f}' for v in res.surface.centre_mm)}",
        *(f"warning {m}" for m in res.messages)))
    if points_out is not None:
        write_points_csv(points_out, res.xyz_mm)
    for m in res.messages:
        print(f"weldscope pool: WARNING: {m}", file=sys.stderr)
    summary = res.summary()
    summary["seconds"] = round(wall, 4)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"wrote {out}: pool depth {res.depth_mm:.3f} mm, width {res.width_mm:.2f} mm, length "
              f"{res.length_mm:.2f} mm; {res.points} points from {res.inliers} of {res.matches} matches "
              f"({100 * res.inlier_rate:.0f} % inliers) in {wall * 1000:.0f} ms"
              + (f"; {len(res.messages)} WARNING(S), see above" if res.messages else ""))
        if points_out is not None:
            print(f"wrote {points_out}: {len(res.xyz_mm)} points (x_mm,y_mm,z_mm)")
    return 0
