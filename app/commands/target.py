"""``weldscope target KIND ... --out FILE.pdf|svg``: a printable calibration target at exact scale.

    weldscope target chessboard --cols 9 --rows 6 --square-mm 25 --out board.pdf
    weldscope target charuco --cols 9 --rows 6 --square-mm 25 --marker-mm 18 --dict DICT_5X5_100 --out b.svg
    weldscope target acircles --cols 4 --rows 11 --spacing-mm 20 --out grid.pdf
    weldscope target chessboard_9x6_20mm --out board.pdf      # a standard definition by name
    weldscope target list                                      # the standard definitions

Also provides the target options shared with ``weldscope calibrate camera``.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from calibration_targets.spec import ARUCO_DICTS, KINDS, TargetSpec, find_target, standard_targets
from core.errors import InputError


def add_target_options(p: argparse.ArgumentParser, pattern_flag: bool = True) -> None:
    """Options that define a target: --target NAME|FILE or --pattern KIND with its sizes."""
    g = p.add_argument_group("target (a standard name / definition file, or the pattern and its sizes)")
    g.add_argument("--target", metavar="NAME|FILE.json",
                   help="standard target name (see 'weldscope target list') or a definition file")
    if pattern_flag:
        g.add_argument("--pattern", choices=KINDS, help="target kind")
    g.add_argument("--cols", type=int, help="inner corners per row (chessboard/ChArUco) or circles per row")
    g.add_argument("--rows", type=int, help="inner corners per column (chessboard/ChArUco) or rows of circles")
    g.add_argument("--square-mm", type=float, default=0.0, help="square side in mm (chessboard, ChArUco)")
    g.add_argument("--marker-mm", type=float, default=0.0, help="ChArUco marker side in mm (default 0.7 x square)")
    g.add_argument("--dict", dest="aruco_dict", default="DICT_5X5_100", choices=ARUCO_DICTS, metavar="DICT",
                   help="ChArUco ArUco dictionary (default DICT_5X5_100)")
    g.add_argument("--first-marker-id", type=int, default=0, help="ChArUco: id of the first marker")
    g.add_argument("--spacing-mm", type=float, default=0.0,
                   help="circle spacing in mm (acircles: row spacing; dots in a row are 2x apart)")
    g.add_argument("--dot-mm", type=float, default=0.0, help="circle diameter in mm (default: half the dot distance)")
    g.add_argument("--margin-mm", type=float, default=0.0, help="white border around the pattern (default one square)")


def spec_from_args(args: argparse.Namespace, kind: str | None = None) -> TargetSpec:
    """The TargetSpec the options describe (raises InputError with what is missing)."""
    if getattr(args, "target", None):
        return find_target(args.target)
    kind = kind or getattr(args, "pattern", None)
    if not kind:
        raise InputError("Say which target: --target NAME|FILE.json, or --pattern KIND --cols N --rows M with its size.")
    if args.cols is None or args.rows is None:
        what = "inner corners (where four squares meet)" if kind in ("chessboard", "charuco") else "circles"
        raise InputError(f"Give the board size: --cols N --rows M, counted as {what}.")
    if kind in ("chessboard", "charuco") and not args.square_mm:
        raise InputError(f"A {kind} needs --square-mm (the side of one square in mm, measured on the print).")
    if kind in ("circles", "acircles") and not args.spacing_mm:
        raise InputError(f"A {kind} grid needs --spacing-mm (the circle spacing in mm).")
    marker = args.marker_mm or (0.7 * args.square_mm if kind == "charuco" else 0.0)
    return TargetSpec(kind=kind, cols=args.cols, rows=args.rows, square_mm=args.square_mm if kind in ("chessboard", "charuco") else 0.0,
                      spacing_mm=args.spacing_mm if kind in ("circles", "acircles") else 0.0,
                      marker_mm=marker, aruco_dict=args.aruco_dict, first_marker_id=args.first_marker_id,
                      circle_diameter_mm=args.dot_mm, margin_mm=args.margin_mm)


def _handler(args: argparse.Namespace) -> int:
    from calibration_targets.render import page_advice, page_size_mm, render_target

    if args.kind == "list":
        targets = standard_targets()
        if args.json:
            print(json.dumps({k: v.to_dict() for k, v in targets.items()}, indent=2))
        else:
            for name, spec in targets.items():
                print(f"{name:24s} {spec.label()}")
        return 0
    if args.kind == "dot-matrix" or args.kind.startswith("dot_matrix") or _is_dot_matrix_file(args.kind):
        return _dot_matrix(args)
    if args.kind in KINDS:
        spec = spec_from_args(args, kind=args.kind)
    else:
        spec = find_target(args.kind)
    if not args.out:
        raise InputError("Give the output file: --out FILE.pdf or --out FILE.svg.")
    path = render_target(spec, args.out, page=args.page)
    advice = page_advice(page_size_mm(spec, args.page))
    if args.save_definition:
        spec.save(args.save_definition)
    if args.json:
        print(json.dumps({"out": str(path), "target": spec.to_dict(), **_page_json(advice)}, indent=2))
    else:
        print(f"wrote {path}: {spec.label()}")
        _print_page(advice)
        if args.save_definition:
            print(f"wrote definition {args.save_definition}")
    return 0


def _page_json(advice) -> dict:
    """The page facts for --json: size (mm), smallest ISO / US paper, and the warning (or null)."""
    def paper(p):
        return None if p is None else {"name": p.name, "orientation": p.orientation, "size_mm": list(p.size_mm)}

    return {"page_mm": [round(advice.page_mm[0], 2), round(advice.page_mm[1], 2)],
            "smallest_paper": {"iso": paper(advice.iso), "us": paper(advice.us)},
            "fits_a4": advice.fits_a4, "warning": advice.warning()}


def _print_page(advice) -> None:
    """The page size, the smallest paper it fits, a warning when it is larger than A4, and how to print."""
    print(advice.summary())
    warning = advice.warning()
    if warning:
        print(f"WARNING: {warning}")
    elif advice.letter_note():
        print(f"note: {advice.letter_note()}")
    print("Print at 100 % scale (no 'fit to page') and measure the 100 mm bar before use.")


def _is_dot_matrix_file(kind: str) -> bool:
    p = Path(kind)
    if p.suffix.lower() != ".json" or not p.exists():
        return False
    try:
        return json.loads(p.read_text(encoding="utf-8")).get("kind") == "dot_matrix"
    except (OSError, ValueError):
        return False


def _dot_matrix(args: argparse.Namespace) -> int:
    """The preset-stereo dot-matrix target (1 mm pitch, red origin dot) by name or definition file."""
    from calibration_targets.dot_matrix import A4_MM, find_dot_target, write_printable
    from calibration_targets.render import page_advice

    target = find_dot_target(None if args.kind == "dot-matrix" else args.kind)
    if not args.out:
        raise InputError("Give the output file: --out FILE.pdf or --out FILE.svg.")
    path = write_printable(target, args.out)
    advice = page_advice(A4_MM)                 # write_printable lays the dot matrix out on A4
    if args.json:
        print(json.dumps({"out": str(path), "target": args.kind, **_page_json(advice)}, indent=2))
    else:
        print(f"wrote {path}: dot-matrix target '{args.kind}'")
        _print_page(advice)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "target", help="Write a printable calibration target (PDF or SVG) at exact scale.",
        description="Write a printable calibration target (PDF or SVG) at exact scale, with a 100 mm scale bar. "
                    "KIND is chessboard, charuco, circles, acircles, dot-matrix, a standard target name (e.g. "
                    "dot_matrix_1mm), or 'list'.")
    p.add_argument("kind", metavar="KIND", help=f"{', '.join(KINDS)}, a standard target name, or 'list'")
    add_target_options(p, pattern_flag=False)
    p.add_argument("--out", help="output file (.pdf or .svg)")
    p.add_argument("--page", default="auto", help="page size: auto (fits the target), A4, A3, A2, letter")
    p.add_argument("--save-definition", metavar="FILE.json", help="also write the target definition file")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_handler)
