"""``weldscope seam IMAGE... [--mm-per-px S] [--arc-roi x,y,w,h] [--model FILE] --json``.

Runs the paper-003 pipeline on still images (each image on its own: no temporal filter) and
prints per image the deviation (mm, seam minus arc centreline, + = image right), confidence,
arc centreline and seam columns. ROI1 and the seam search band are located on the first image
unless given (ROIs given must lie inside the image). Every image gets an entry: one where no
seam can be measured (no arc, a black frame, no seam) is a hold (``deviation_mm`` null, with
its ``reason``); a file that is missing or not an image gets an ``error`` and makes the exit
code 2 after the others were printed.
"""
from __future__ import annotations

import json
from pathlib import Path

from core.errors import InputError


def parse_rect(text: str | None, what: str) -> tuple[int, int, int, int] | None:
    if not text:
        return None
    try:
        vals = [int(round(float(v))) for v in text.split(",")]
    except ValueError as exc:
        raise InputError(f"{what} must be x,y,w,h in pixels (e.g. 450,280,350,140); got '{text}'") from exc
    if len(vals) != 4 or vals[2] <= 0 or vals[3] <= 0:
        raise InputError(f"{what} must be four numbers x,y,w,h with positive w and h; got '{text}'")
    return tuple(vals)  # type: ignore[return-value]


def register(subparsers) -> None:
    p = subparsers.add_parser("seam", help="Seam deviation from K-TIG arc images (paper 003 pipeline).",
                              description=__doc__.splitlines()[0])
    p.add_argument("images", nargs="+", help="image files (PNG, JPEG, TIFF; grey or colour)")
    p.add_argument("--mm-per-px", type=float, default=0.023, help="lateral scale near the pool (default 0.023, the paper's)")
    p.add_argument("--arc-roi", help="ROI1 x,y,w,h in px (default: located from the brightest blob)")
    p.add_argument("--search-roi", help="seam search band x,y,w,h in px (default: found by a whole-image scan)")
    p.add_argument("--model", help="seam-window model file (default: the shipped model)")
    p.add_argument("--min-confidence", type=float, default=0.5)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    import cv2

    from core.seam.model_file import load_model
    from core.seam.pipeline import SeamConfig, process_images

    if args.mm_per_px <= 0:
        raise InputError("--mm-per-px must be positive")
    arc_roi, search_roi = parse_rect(args.arc_roi, "--arc-roi"), parse_rect(args.search_roi, "--search-roi")
    model = load_model(args.model)
    images, names, errors = [], [], {}
    for name in args.images:
        p = Path(name)
        if not p.exists():
            errors[str(p)] = f"{p} does not exist"
            continue
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None:
            errors[str(p)] = f"{p} is not a readable image (PNG, JPEG, TIFF, BMP)"
            continue
        if img.ndim == 3 and img.shape[2] == 4:
            img = img[:, :, :3]
        images.append(img)
        names.append(str(p))
    shapes = {im.shape[:2] for im in images}
    if len(shapes) > 1:
        raise InputError("the images have different sizes; the ROIs are set once per sensor, so run them separately: "
                         + ", ".join(f"{n} {im.shape[1]}x{im.shape[0]}" for n, im in zip(names, images)))
    cfg = SeamConfig(arc_roi=arc_roi, search_roi=search_roi, mm_per_px=args.mm_per_px,
                     min_confidence=args.min_confidence)
    # the ROIs are checked against the image size here (InputError naming both)
    results = dict(zip(names, process_images(images, model, cfg))) if images else {}
    frames = []
    for name in (str(Path(n)) for n in args.images):
        if name in errors:
            frames.append({"image": name, "deviation_mm": None, "confidence": 0.0, "arc_u_px": None,
                           "seam_u_px": None, "seam_v_px": None, "seam_tip_u_px": None, "valid": False,
                           "reason": "", "error": errors[name]})
            continue
        r = results[name]
        frames.append({
            "image": name,
            "deviation_mm": r.raw_deviation_mm if r.valid else None,
            "confidence": round(r.confidence, 4),
            "arc_u_px": r.arc_u_px,
            "seam_u_px": r.seam_u_px,
            "seam_v_px": r.seam_v_px,
            "seam_tip_u_px": r.seam_tip_u_px,
            "valid": r.valid,
            "reason": r.reason,
            "noise": r.noise,
            "elapsed_ms": round(r.elapsed_ms, 2),
        })
    if args.json:
        print(json.dumps({"frames": frames, "mm_per_px": args.mm_per_px}, indent=2))
    else:
        for f in frames:
            if f.get("error"):
                continue
            dev = f"{f['deviation_mm']:+.3f} mm" if f["deviation_mm"] is not None else "hold"
            print(f"{f['image']}: {dev}  confidence {f['confidence']:.2f}"
                  + (f"  ({f['reason']})" if f["reason"] else ""))
    if errors:  # every readable image was processed (and printed); the exit code says some were not
        raise InputError("; ".join(errors.values()))
    return 0
