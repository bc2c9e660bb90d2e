"""``weldscope calibrate camera``: camera intrinsics from a folder of target images.

    weldscope calibrate camera --images DIR --pattern chessboard --cols 9 --rows 6 --square-mm 10 --out camera.json
    weldscope calibrate camera --images DIR --target charuco_9x6_20mm --out camera.json --model standard
    weldscope calibrate camera --images NEW_DIR --target ... --verify camera.json     # no solve, no write

cols/rows count inner corners (chessboard, ChArUco) or circles. Exit code 2 with a message
naming the images when too few views are detected, and when the solve is implausible (RMS far
above the detector's error, undetermined or absurd focal lengths, views that disagree with the
model: usually a wrong pattern kind or size; the message names what looks wrong and, when it
can find it, the target that is in the images). ``--force`` saves an implausible result anyway
(the file records it). The output file is written atomically only after an accepted solve, so a
previous calibration is never damaged.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from dataclasses import replace

from app.commands.target import add_target_options, spec_from_args
from calibration_targets.spec import TargetSpec
from core.calib.camera_file import camera_calibration_dict, load_camera_calibration, save_camera_calibration
from core.calib.detect import Detection, detect_files, detect_target, list_images, read_image
from core.calib.intrinsics import (
    MIN_VIEWS, MODEL_CHOICES, ImplausibleCalibrationError, calibrate_intrinsics, verify_intrinsics,
)
from core.errors import InputError, WeldscopeError
from core.progress import Progress


def _stderr_progress(enabled: bool) -> Progress | None:
    if not enabled:
        return None
    return Progress(lambda f, t: print(f"\r[{f:4.0%}] {t[:70]:70s}", end="", file=sys.stderr, flush=True))


def _handler(args: argparse.Namespace) -> int:
    spec = spec_from_args(args)
    files = list_images(args.images)
    prog = _stderr_progress(args.progress)
    dets = detect_files(files, spec, skip_unreadable=args.skip_unreadable, progress=prog)
    if prog:
        print(file=sys.stderr)
    failed = [d for d in dets if not d.found]

    if args.verify:
        cal = load_camera_calibration(args.verify)
        res = verify_intrinsics(cal.camera, dets)
        out = {
            "calibration": str(args.verify), "views": res.n_views, "views_failed": res.n_failed,
            "rms_px": res.rms_px, "calibration_rms_px": cal.rms_px,
            "per_view_rms_px": {v.name: v.rms_px for v in res.views if v.used},
            "failed": {d.name: d.message for d in failed},
        }
        if args.json:
            print(json.dumps(out, indent=2))
        else:
            print(f"verified {args.verify} on {res.n_views - res.n_failed} of {res.n_views} views "
                  f"(no re-solve): RMS {res.rms_px:.3f} px (calibration: {cal.rms_px:.3f} px)")
            for v in res.views:
                print(f"  {v.name}: " + (f"{v.rms_px:.3f} px" if v.used else f"not used: {v.reason}"))
            if res.rms_px > 2 * cal.rms_px + 0.2:
                print("warning: the calibration fits these views much worse than its own views; "
                      "the lens focus or zoom may have changed: recalibrate.")
        return 0

    result = calibrate_intrinsics(
        dets, model=args.model, reject_outliers=not args.no_reject, min_views=args.min_views,
        fix_principal_point=args.fix_principal_point, fix_aspect_ratio=args.fix_aspect_ratio,
        camera_id=args.camera_id or "camera", holdout=not args.no_holdout, progress=prog, target=spec,
    )
    if prog:
        print(file=sys.stderr)
    refuse = bool(result.problems) and not args.force
    doc = camera_calibration_dict(
        result, spec.to_dict(), camera_id=args.camera_id, forced=args.force,
        inputs={"images_dir": str(Path(args.images).resolve()), "images": [p.name for p in files]},
    )
    out_path = save_camera_calibration(args.out, doc) if args.out and not refuse else None
    if args.json:
        print(json.dumps({k: doc[k] for k in ("camera_matrix", "dist_coeffs", "image_size", "distortion_model", "rms_px",
                                             "holdout_rms_px", "per_view_rms_px", "std_intrinsics", "views_used",
                                             "views_rejected", "warnings", "problems", "forced")}
                         | {"out": str(out_path) if out_path else None,
                            "not_detected": {d.name: d.message for d in failed},
                            "corners_dropped": {d.name: d.note for d in dets if d.found and d.note}}, indent=2))
    else:
        print(f"target: {spec.label()}")
        print(f"images: {len(files)} in {args.images}; target detected in {len(dets) - len(failed)}")
        print(result.summary())
        for d in dets:
            if d.found and d.note:
                print(f"corners in {d.name}: {d.note}")
        if out_path:
            print(f"wrote {out_path}" + (" (forced: the problems above are recorded in the file)" if result.problems else ""))
        elif not refuse:
            print("no --out given: nothing written")
    if refuse:
        hints = target_hints(files, dets, spec)
        kept = (f" Nothing was written: {args.out} is unchanged." if args.out else " Nothing was written.")
        raise ImplausibleCalibrationError(result, (hints + " " if hints else "") + kept.strip()
                                          + " Use --force to save it anyway.")
    return 0


def _alternatives(spec: TargetSpec) -> list[TargetSpec]:
    """Targets that are often confused with ``spec``, most likely first: the other circle-grid
    kind, and larger chessboards (up to 3 more corners each way, largest first: a detector can
    lock onto part of a larger grid)."""
    out: list[TargetSpec] = []
    if spec.kind in ("circles", "acircles"):
        other = "acircles" if spec.kind == "circles" else "circles"
        for c, r in ((spec.cols, spec.rows), (spec.rows, spec.cols)):
            try:
                out.append(replace(spec, kind=other, cols=c, rows=r, name="", circle_diameter_mm=0.0))
            except InputError:
                pass
    if spec.kind == "chessboard":
        sizes = [(spec.cols + i, spec.rows + j) for i in range(4) for j in range(4) if i or j]
        sizes.sort(key=lambda cr: -(cr[0] * cr[1]))
        for c, r in sizes:
            out.append(replace(spec, cols=c, rows=r, name=""))
    return out


def target_hints(files: list[Path], dets: list[Detection], spec: TargetSpec, max_images: int = 2) -> str:
    """After an implausible solve: look for the target that is really in the images (fast search
    on a few images) and say which options to use; also repeat the detector's own diagnosis."""
    found_names = [d.name for d in dets if d.found][:max_images]
    by_name = {p.name: p for p in files}
    images = []
    for name in found_names:
        try:
            images.append((name, read_image(by_name[name])))
        except (KeyError, WeldscopeError):
            continue
    hint = ""
    # Sizes the detector's own diagnosis of the failed views suggests go first.
    suggested = []
    for d in dets:
        for c, r in re.findall(r"--cols (\d+) --rows (\d+)", d.message or "") if not d.found else []:
            if (int(c), int(r)) not in suggested and (int(c), int(r)) != (spec.cols, spec.rows):
                suggested.append((int(c), int(r)))
    alts = []
    for c, r in suggested:
        try:
            alts.append(replace(spec, cols=c, rows=r, name=""))
        except InputError:
            pass
    alts += [a for a in _alternatives(spec) if (a.kind, a.cols, a.rows) not in {(b.kind, b.cols, b.rows) for b in alts}]
    for alt in alts:
        hits = []
        for name, img in images:  # stop at the first image without it
            if not detect_target(img, alt, fast=True).found:
                break
            hits.append(name)
        if images and len(hits) == len(images):
            if alt.kind != spec.kind:
                article = "An" if alt.label()[0] in "aeiou" else "A"
                hint = (f"{article} {alt.label()} is in view of {', '.join(hits)}: use --pattern {alt.kind} "
                        f"--cols {alt.cols} --rows {alt.rows} if that is your target.")
            else:
                bigger = "larger " if alt.n_points > spec.n_points else ""
                hint = (f"A {bigger}{alt.kind} with {alt.cols} x {alt.rows} "
                        + ("inner corners" if alt.kind == "chessboard" else "points")
                        + f" is in view of {', '.join(hits)}: use --cols {alt.cols} --rows {alt.rows} if that is your board.")
            break
    diag = [f"{d.name}: {d.message}" for d in dets if not d.found and "--cols" in (d.message or "")]
    if diag:
        hint += (" " if hint else "") + "The detector also says: " + diag[0] + "."
    return hint


def register_calibrate(sub) -> None:
    p = sub.add_parser(
        "camera", help="Camera intrinsics from images of a chessboard, ChArUco board or circle grid.",
        description="Camera intrinsics (Zhang's method) from a folder of target images (PNG/JPEG/BMP/TIFF). "
                    "cols/rows count inner corners (chessboard, ChArUco) or circles.")
    p.add_argument("--images", required=True, metavar="DIR", help="folder with the calibration images")
    add_target_options(p)
    p.add_argument("--out", metavar="FILE.json", help="calibration file to write (atomically)")
    p.add_argument("--model", default="auto", choices=MODEL_CHOICES,
                   help="distortion model (auto: k1,k2 below 10 views, else k1,k2,p1,p2,k3)")
    p.add_argument("--camera-id", help="identity of the camera (serial number); stored in the file")
    p.add_argument("--no-reject", action="store_true", help="keep every view (no automatic outlier rejection)")
    p.add_argument("--no-holdout", action="store_true", help="skip the held-out cross-validation figure")
    p.add_argument("--fix-principal-point", action="store_true", help="keep the principal point at the image centre")
    p.add_argument("--fix-aspect-ratio", action="store_true", help="force fx = fy")
    p.add_argument("--min-views", type=int, default=MIN_VIEWS, help=f"fewest usable views (default {MIN_VIEWS})")
    p.add_argument("--skip-unreadable", action="store_true", help="list unreadable images as failed instead of stopping")
    p.add_argument("--force", action="store_true",
                   help="save the result even when it does not look plausible (the problems are recorded in the file)")
    p.add_argument("--verify", metavar="CAL.json", help="report the error of this calibration on the images; no solve, no write")
    p.add_argument("--progress", action="store_true", help="show progress on stderr")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_handler)
