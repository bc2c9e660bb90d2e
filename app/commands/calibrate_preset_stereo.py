"""``weldscope calibrate preset-stereo``: the dot-matrix stereo calibration from two image folders.

    weldscope calibrate preset-stereo --left DIR --right DIR --pitch-mm 1 --step-mm 0.5 \
        --first-mm -10 --out preset.json

Images sorted by file name are the planes in order: the image at 0-based position i is at
y = first + i * step (mm). Messages call it "plane i+1 of N (y = ... mm), FILE"; the JSON
summary identifies planes by their 0-based ``index`` only (see docs/preset-stereo.md).
``--simulate DIR`` first renders the simulated "dot-planes" session into DIR/left and DIR/right
(to try the command without a rig).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from core.errors import InputError

IMAGE_SUFFIXES = (".png", ".bmp", ".tif", ".tiff", ".jpg", ".jpeg")


def register_calibrate(sub) -> None:
    p = sub.add_parser(
        "preset-stereo",
        help="Preset dot-matrix stereo calibration (paper 002) from left/right image folders.",
        description="Build the preset coordinate-system stereo lookup from synchronised image pairs of the "
                    "dot-matrix target stepped through planes y = first + i * step. Images are paired and "
                    "ordered by file name.",
    )
    p.add_argument("--left", help="folder of left-camera images (one per plane, sorted by name)")
    p.add_argument("--right", help="folder of right-camera images (same count)")
    p.add_argument("--pitch-mm", type=float, default=1.0, help="dot pitch of the printed target (default 1)")
    p.add_argument("--step-mm", type=float, default=0.5, help="stage step between planes (default 0.5)")
    p.add_argument("--first-mm", type=float, default=-10.0, help="stage position of the first plane (default -10)")
    p.add_argument("--target", default=None, help="dot-matrix target name or .json (default dot_matrix_1mm)")
    p.add_argument("--out", required=True, help="calibration file to write (versioned JSON)")
    p.add_argument("--strict", action="store_true", help="fail when any plane is refused")
    p.add_argument("--classical-out", default=None,
                   help="also write the classical (calibrateCamera + stereoCalibrate) calibration here")
    p.add_argument("--simulate", metavar="DIR", default=None,
                   help="render the simulated dot-planes session into DIR/left, DIR/right first and use it")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def list_images(folder: str | Path, what: str) -> list[Path]:
    d = Path(folder)
    if not d.is_dir():
        raise InputError(f"The {what} folder {d} does not exist.")
    files = sorted(p for p in d.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    if not files:
        raise InputError(f"The {what} folder {d} has no images ({', '.join(IMAGE_SUFFIXES)}).")
    return files


def read_image(path: Path) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{path} cannot be read as an image (damaged or not an image file).")
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    return img


def write_simulated_session(out_dir: str | Path, first_mm: float, step_mm: float, n_planes: int = 41,
                            seed: int = 0) -> tuple[Path, Path]:
    """Render the dot-planes scene into out_dir/left and out_dir/right (PNG, plane order by name)."""
    import cv2

    from core.sim.dot_planes import DotPlanesScene

    out = Path(out_dir)
    dl, dr = out / "left", out / "right"
    dl.mkdir(parents=True, exist_ok=True)
    dr.mkdir(parents=True, exist_ok=True)
    scene = DotPlanesScene(first_mm=first_mm, step_mm=step_mm, n_planes=n_planes, seed=seed)
    for i in range(n_planes):
        f = scene.render_plane(i)
        cv2.imwrite(str(dl / f"plane_{i:03d}.png"), f.image)
        cv2.imwrite(str(dr / f"plane_{i:03d}.png"), f.right)
        if sys.stderr.isatty():
            print(f"\rrendered {i + 1}/{n_planes} planes", end="", file=sys.stderr)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    return dl, dr


def run(args) -> int:
    from calibration_targets.dot_matrix import find_dot_target
    from core.calib.classical_stereo import calibrate_classical_stereo
    from core.calib.preset_stereo import calibrate_preset_stereo
    from core.progress import Progress

    if args.step_mm <= 0:
        raise InputError(f"--step-mm must be > 0 (got {args.step_mm}).")
    if args.simulate:
        args.left, args.right = (str(p) for p in write_simulated_session(args.simulate, args.first_mm, args.step_mm))
    if not args.left or not args.right:
        raise InputError("--left DIR and --right DIR are required (or --simulate DIR).")
    target = find_dot_target(args.target)
    if abs(target.pitch_mm - args.pitch_mm) > 1e-9:
        # Never rescale a target silently: a wrong pitch scales every reconstruction (x and z by
        # the ratio) while the stage steps keep y right, and nothing downstream can tell.
        raise InputError(
            f"--pitch-mm {args.pitch_mm:g} does not match the target '{args.target or 'dot_matrix_1mm'}' "
            f"({target.pitch_mm:g} mm pitch). Measure the printed target; if its pitch really is "
            f"{args.pitch_mm:g} mm, describe it in a definition file (copy calibration_targets/dot_matrix_1mm.json, "
            "set pitch_mm and dot_diameter_mm) and pass it with --target FILE.json. Nothing was written.")
    fl, fr = list_images(args.left, "left"), list_images(args.right, "right")
    if len(fl) != len(fr):
        raise InputError(
            f"{len(fl)} images in {args.left} but {len(fr)} in {args.right}: the planes are paired by sorted file "
            "name, so both folders must hold one image per plane. Remove or re-take the unpaired images.")
    ys = [args.first_mm + i * args.step_mm for i in range(len(fl))]
    left = [read_image(p) for p in fl]
    right = [read_image(p) for p in fr]
    tty = sys.stderr.isatty()
    prog = Progress(lambda f, t: print(f"\r{f * 100:5.1f} % {t:60.60s}", end="", file=sys.stderr)) if tty else None
    res = calibrate_preset_stereo(left, right, ys, target, strict=args.strict,
                                  sources_left=[str(p) for p in fl], sources_right=[str(p) for p in fr],
                                  progress=prog)
    if tty:
        print(file=sys.stderr)
    cal = res.calibration
    cal.meta["inputs"] = {"left": str(Path(args.left).resolve()), "right": str(Path(args.right).resolve()),
                          "first_mm": args.first_mm, "step_mm": args.step_mm, "pitch_mm": args.pitch_mm}
    cal.save(args.out)
    summary = {"calibration": str(args.out), **res.summary()}
    if args.classical_out:
        used = res.used
        cl = calibrate_classical_stereo([ys[i] for i in used], [res.detections_left[i].plane_dots() for i in used],
                                        [res.detections_right[i].plane_dots() for i in used], target.pitch_mm,
                                        cal.image_size)
        cl.save(args.classical_out)
        summary["classical"] = {"file": str(args.classical_out), "rms_px": cl.rms_px}
    for line in plane_warnings(res.planes):
        print(line, file=sys.stderr)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        v = res.validation
        n = len(res.planes)
        print(f"wrote {args.out}: {summary['planes_used']} of {n} planes used "
              f"(y {cal.planes_y_mm[0]:+.2f} .. {cal.planes_y_mm[-1]:+.2f} mm)"
              + (f"; partial: {_numbers(res, 'partial')}" if summary["planes_partial"] else "")
              + (f"; refused: {_numbers(res, 'refused')}" if summary["planes_refused"] else ""))
        if v.get("n_points"):
            print(f"validation (leave-one-plane-out, {v['n_reconstructed']} dots): mean {v['mean_abs_error_mm']:.4f} mm, "
                  f"max {v['max_abs_error_mm']:.4f} mm, max relative length error {v['max_relative_error_pct']:.3f} %")
    return 0


def _numbers(res, status: str) -> str:
    """"plane 16 (y = -2.50 mm), ..." for the planes of one status (1-based numbers, as in the messages)."""
    return ", ".join(f"plane {r.number} (y = {r.y_mm:+.2f} mm)" for r in res.planes if r.status == status)


def plane_warnings(planes) -> list[str]:
    """stderr lines: per refused or partial plane, the decision first, then its messages."""
    out = []
    for r in planes:
        if r.status == "refused":
            out.append(f"warning: {r.label()} REFUSED, left out of the calibration; re-take it:")
        elif r.messages:
            out.append(f"warning: {r.label()} " + ("PARTIAL, used where its dots were found:" if r.status == "partial"
                                                   else "used:"))
        out.extend(f"  {m}" for m in r.messages)
    return out
