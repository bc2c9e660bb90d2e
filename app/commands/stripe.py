"""``weldscope stripe IMAGE... [--json]``: sub-pixel laser-stripe centre points of images.

    weldscope stripe frame_001.png frame_002.png --json > stripes.json
    weldscope stripe photo.jpg --orientation auto --channel auto

JSON: ``{"images": [{"image": PATH, "points": [[u, v, intensity, width_px, flags], ...], ...}]}``,
one entry per image in the given order; u, v in px (origin at the top-left pixel centre),
intensity in DN, width_px the stripe's Gaussian sigma across the line, flags a bit set
(1 saturated, 2 weak, 4 doubled, 16 edge: the line lies on an intensity step, its centre is pulled).
Images without a line get an empty list and a warning on
stderr; the exit code is 1 only when no image has a line.
"""
from __future__ import annotations

import argparse
import json
import sys



def add_stripe_options(p: argparse.ArgumentParser, orientation_default: str = "auto",
                       max_width_default: float = 4.0) -> None:
    g = p.add_argument_group("stripe detector")
    g.add_argument("--orientation", choices=("auto", "horizontal", "vertical"), default=orientation_default,
                   help="line direction: horizontal = one point per column (profile sensor), vertical = per row, "
                        f"auto = pick (default {orientation_default})")
    g.add_argument("--channel", choices=("auto", "grey", "blue", "green", "red"), default="auto",
                   help="colour images: laser colour (its excess over the other channels) or grey; auto picks")
    g.add_argument("--sigma-px", type=float, default=None,
                   help="Gaussian derivative scale in px (default: from the measured line width)")
    g.add_argument("--min-contrast", type=float, default=8.0, help="smallest line contrast in DN (8-bit scale)")
    g.add_argument("--max-width-px", type=float, default=max_width_default,
                   help=f"widest line sigma in px; wider ridges are rejected (default {max_width_default:g})")
    g.add_argument("--all-points", action="store_true",
                   help="every ridge point (several per column where the line is steep or doubled)")


def stripe_params_from_args(args: argparse.Namespace):
    from core.laser.stripe import StripeParams

    return StripeParams(sigma_px=args.sigma_px, min_contrast_dn=args.min_contrast, max_width_px=args.max_width_px,
                        orientation=args.orientation, channel=args.channel, all_points=args.all_points).validated()


def _handler(args: argparse.Namespace) -> int:
    from core.calib.detect import read_image
    from core.laser.stripe import extract_stripe

    params = stripe_params_from_args(args)
    entries = []
    n_with = 0
    for path in args.images:
        img = read_image(path)
        pts = extract_stripe(img, params)
        rows = [[round(float(u), 4), round(float(v), 4), round(float(i), 1), round(float(w), 3), int(f)]
                for u, v, i, w, f in zip(pts.u, pts.v, pts.intensity, pts.width_px, pts.flags)]
        if rows:
            n_with += 1
        else:
            print(f"weldscope stripe: warning: {path}: no laser line found (no continuous ridge of contrast >= "
                  f"{args.min_contrast:g} DN and sigma <= {args.max_width_px:g} px across {params.min_run_px}+ columns "
                  "or rows); check the exposure and that the laser is on.", file=sys.stderr)
        entries.append({"image": str(path), "width": pts.image_size[0], "height": pts.image_size[1],
                        "orientation": pts.orientation, "channel": pts.channel,
                        "sigma_px": pts.meta.get("sigma_px"), "flag_counts": pts.flag_counts(), "points": rows})
    if args.json:
        print(json.dumps({"schema_version": 1, "columns": ["u_px", "v_px", "intensity_dn", "width_px", "flags"],
                          "flags": {"1": "saturated", "2": "weak", "4": "doubled", "16": "edge"}, "images": entries}, indent=2))
    else:
        for e in entries:
            fc = e["flag_counts"]
            print(f"{e['image']}: {len(e['points'])} points ({e['orientation']}, {e['channel']}, sigma "
                  f"{e['sigma_px']} px); flagged: {fc['saturated']} saturated, {fc['weak']} weak, {fc['doubled']} doubled, "
                  f"{fc['edge']} edge")
    return 0 if n_with else 1


def register(subparsers) -> None:
    p = subparsers.add_parser("stripe", help="Sub-pixel laser-line centre points of images (Steger).",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("images", nargs="+", metavar="IMAGE", help="image files (PNG, JPEG, BMP, TIFF; grey or colour)")
    p.add_argument("--json", action="store_true", help="print the points as JSON")
    add_stripe_options(p)
    p.set_defaults(func=_handler)

