"""``weldscope calibrate light-plane``: the laser light plane from board images.

    weldscope calibrate light-plane --camera camera.json --images DIR --target chessboard_6x8_40mm --out plane.json
    weldscope calibrate light-plane --camera camera.json --images DIR --pattern chessboard --cols 9 --rows 6 \\
        --square-mm 3 --out plane.json

DIR holds, per board pose, either a pair ``NAME_board.EXT`` (laser off) + ``NAME_laser.EXT`` (laser
on, same pose), or one image ``NAME.EXT`` showing both the board and the line. The plane file
(docs/laser.md) gives the plane as a unit normal and distance in the camera frame (mm) with its
residuals. It is written atomically and only after a successful fit: a bad image set never
damages an existing file.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from core.errors import CalibrationError, InputError


def find_views(folder: str | Path) -> tuple[list[tuple[str, Path | None, Path]], list[str]]:
    """[(name, board_path or None, laser_path)] of a folder, and notes about unpaired files."""
    from core.calib.detect import list_images

    files = list_images(folder)
    boards, lasers, singles = {}, {}, []
    for f in files:
        stem = f.stem
        if stem.lower().endswith("_board"):
            boards[stem[:-6]] = f
        elif stem.lower().endswith("_laser"):
            lasers[stem[:-6]] = f
        else:
            singles.append(f)
    views: list[tuple[str, Path | None, Path]] = []
    notes = []
    for name in sorted(set(boards) | set(lasers)):
        if name in lasers:
            views.append((name, boards.get(name), lasers[name]))
            if name not in boards:
                notes.append(f"{lasers[name].name}: no {name}_board image (laser off, same pose); used as a single "
                             "image that shows both the board and the line")
        else:
            notes.append(f"{boards[name].name}: no {name}_laser image (laser on, same pose) next to it; skipped")
    views += [(f.stem, None, f) for f in singles]
    views.sort(key=lambda v: v[0])
    return views, notes


def named(name: str, message: str) -> str:
    """``message`` prefixed with the view name unless it already names it."""
    return message if name and name in message else f"{name}: {message}"


def calibrate_from_folder(camera, spec, folder, stripe_params=None, progress=None):
    """Observe every view of ``folder`` and fit the plane. Returns (fit, observations, failures, notes, views).

    ``failures`` maps a view name to a message that names the view; poses that the fit left out
    (their line is not on the plane of the others) are added to it. Raises CalibrationError,
    listing every view's problem and every unpaired file, when fewer than two views can be used.
    """
    from core.calib.detect import read_image
    from core.laser.plane import fit_light_plane, observe_view
    from core.progress import report

    views, notes = find_views(folder)
    obs, failures = [], {}
    for k, (name, bpath, lpath) in enumerate(views):
        report(progress, 0.9 * k / max(len(views), 1), f"{name}")
        try:
            laser = read_image(lpath)
            board = read_image(bpath) if bpath is not None else None
            o, _det = observe_view(camera, spec, laser, board, name=name, stripe_params=stripe_params)
            obs.append(o)
        except (CalibrationError, InputError) as exc:
            failures[name] = named(name, str(exc))
    if len(obs) < 2:
        problems = list(failures.values()) + [n for n in notes if n.endswith("skipped")]
        if not problems:
            problems = ["the folder holds no images (PNG, JPEG, BMP or TIFF)"]
        raise CalibrationError(
            f"Only {len(obs)} of {len(views)} views in {folder} could be used (at least 2 are needed); nothing was "
            "written. Each pose needs NAME_board.EXT (laser off) + NAME_laser.EXT (laser on, same pose), or one "
            "NAME.EXT showing both the board and the line. Problems:\n  - " + "\n  - ".join(problems))
    fit = fit_light_plane(obs, progress=None)
    failures.update(fit.rejected)
    report(progress, 1.0, "done")
    return fit, obs, failures, notes, views


def _handler(args: argparse.Namespace) -> int:
    from app.commands.stripe import stripe_params_from_args
    from app.commands.target import spec_from_args
    from core.calib.camera_file import load_camera_calibration
    from core.laser.plane_file import light_plane_dict, save_light_plane
    from core.progress import Progress

    cal = load_camera_calibration(args.camera)
    spec = spec_from_args(args)
    prog = Progress(lambda f, t: print(f"\r[{f:4.0%}] {t[:60]:60s}", end="", file=sys.stderr, flush=True)) if args.progress else None
    fit, obs, failures, notes, views = calibrate_from_folder(cal.camera, spec, args.images, stripe_params_from_args(args), prog)
    if prog:
        print(file=sys.stderr)
    doc = light_plane_dict(fit, cal.camera, obs, target=spec.to_dict(), camera_file=str(Path(args.camera).resolve()),
                           inputs={"images_dir": str(Path(args.images).resolve()),
                                   "views": [{"name": n, "board": b.name if b else None, "laser": l.name}
                                             for n, b, l in views],
                                   "failed": failures, "notes": notes})
    save_light_plane(args.out, doc)
    if args.json:
        print(json.dumps({"out": str(args.out), "normal": doc["normal"], "distance_mm": doc["distance_mm"],
                          "residuals": doc["residuals"], "conditioning": doc["conditioning"],
                          "warnings": doc["warnings"], "failed": failures, "notes": notes}, indent=2))
    else:
        n = fit.plane.normal
        print(f"light plane: normal ({n[0]:.5f}, {n[1]:.5f}, {n[2]:.5f}), distance {fit.plane.distance_mm:.3f} mm "
              f"(camera frame); triangulation angle {fit.triangulation_deg:.1f} deg")
        print(f"residuals: RMS {fit.rms_mm:.4f} mm, max {fit.max_mm:.4f} mm over {fit.n_inliers} of {fit.n_points} "
              f"points from {len(obs)} poses")
        for p in fit.per_pose:
            print(f"  {p['name']}: {p['n_inliers']}/{p['n_points']} points, RMS {p['rms_mm']:.4f} mm, max {p['max_mm']:.4f} mm")
        for msg in failures.values():
            print(f"  not used: {msg}")
        for msg in notes:
            print(f"  note: {msg}")
        for w in fit.warnings:
            if w not in fit.rejected.values():
                print(f"warning: {w}")
        print(f"written: {args.out}")
    return 0


def register_calibrate(sub) -> None:
    from app.commands.stripe import add_stripe_options
    from app.commands.target import add_target_options

    p = sub.add_parser("light-plane", help="Laser light plane from board images (pairs or single images).",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--camera", required=True, metavar="CAMERA.json", help="camera calibration file")
    p.add_argument("--images", required=True, metavar="DIR", help="folder of board images (see above)")
    p.add_argument("--out", required=True, metavar="PLANE.json", help="light-plane file to write")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--progress", action="store_true", help="show progress on stderr")
    from core.laser.plane import CALIB_MAX_WIDTH_PX

    add_target_options(p)
    add_stripe_options(p, max_width_default=CALIB_MAX_WIDTH_PX)
    p.set_defaults(func=_handler)
