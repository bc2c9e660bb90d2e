"""``weldscope pool``: reconstruct the weld-pool surface from one synchronised stereo pair.

    weldscope pool --calibration preset.json --left L.png --right R.png --out surface.ply \\
                   [--points-out xyz.csv] [--json]

Writes the surface mesh (PLY, world mm) and optionally the triangulated points (CSV
``x_mm,y_mm,z_mm``). With ``--json`` prints ``{"matches", "inliers", "inlier_rate", "points",
"depth_mm", "width_mm", "length_mm", "seconds"}`` (docs/weld-pool.md). The calibration is a
preset (dot-matrix) stereo calibration (``weldscope calibrate preset-stereo``); a classical
stereo calibration file is accepted too.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from core.errors import InputError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "pool", help="Reconstruct the weld-pool surface from a stereo pair (PLY mesh + JSON summary).",
        description="Reconstruct the 3-D weld-pool surface from one synchronised left/right image pair "
                    "through a preset (dot-matrix) stereo calibration (paper 002).")
    p.add_argument("--calibration", required=True, help="preset stereo calibration JSON (or classical stereo)")
    p.add_argument("--left", required=True, help="left image (PNG/JPEG/TIFF, colour)")
    p.add_argument("--right", required=True, help="right image, same size, same instant")
    p.add_argument("--out", required=True, help="surface mesh to write (.ply, world mm)")
    p.add_argument("--points-out", help="CSV of the triangulated points: x_mm,y_mm,z_mm")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def read_image(path: str | Path, what: str) -> np.ndarray:
    """Read an image file (8- or 16-bit, grey or colour) as loaded by OpenCV (BGR)."""
    import cv2

    path = Path(path)
    if not path.exists():
        raise InputError(f"The {what} {path} does not exist.")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"The {what} {path} cannot be read as an image (PNG, JPEG, TIFF or BMP expected).")
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    return img


def run(args) -> int:
    from app.commands.stereo_triangulate import load_stereo_calibration
    from core.stereo.pipeline import PoolReconstructor
    from core.stereo.pool_files import write_points_csv, write_surface_ply
    from core.stereo.triangulate import triangulator_for

    out = Path(args.out)
    if out.suffix.lower() != ".ply":
        raise InputError(f"--out {out}: the surface is written as a PLY mesh; give a file name ending in .ply.")
    cal = load_stereo_calibration(args.calibration)
    left = read_image(args.left, "left image")
    right = read_image(args.right, "right image")
    rec = PoolReconstructor(triangulator_for(cal, f"calibration {args.calibration}"))
    try:
        t0 = time.perf_counter()
        res = rec.reconstruct(left, right, names=(f"left image {args.left}", f"right image {args.right}"))
        wall = time.perf_counter() - t0
    finally:
        rec.close()
    write_surface_ply(out, res.surface, comments=(
        f"left {Path(args.left).name} right {Path(args.right).name} calibration {Path(args.calibration).name}",
        f"depth_mm {res.depth_mm:.4f} width_mm {res.width_mm:.4f} length_mm {res.length_mm:.4f}",
        f"centre_mm {' '.join(f'{v:.4f}' for v in res.surface.centre_mm)}"))
    if args.points_out:
        write_points_csv(args.points_out, res.xyz_mm)
    for m in res.messages:
        print(f"weldscope pool: warning: {m}", file=sys.stderr)
    summary = res.summary()
    summary["seconds"] = round(wall, 4)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"wrote {out}: pool depth {res.depth_mm:.3f} mm, width {res.width_mm:.2f} mm, length "
              f"{res.length_mm:.2f} mm; {res.points} points from {res.inliers} of {res.matches} matches "
              f"({100 * res.inlier_rate:.0f} % inliers) in {wall * 1000:.0f} ms")
        if args.points_out:
            print(f"wrote {args.points_out}: {len(res.xyz_mm)} points (x_mm,y_mm,z_mm)")
    return 0
