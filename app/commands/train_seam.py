"""``weldscope train-seam --out FILE [--frames N] [--labels FILE.json]``: train the seam-window SVMs.

Windows come from the K-TIG simulator (it labels its own frames) and, with ``--labels``, from
real frames a technician labelled: a JSON file
``{"schema_version": 1, "frames": [{"image": "path.png", "seam_u_px": 612.5, "seam_v_px": 510.0}, ...]}``
(``seam_u_px: null`` for a frame without a seam). The model file holds its training report.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from core.errors import InputError


def register(subparsers) -> None:
    p = subparsers.add_parser("train-seam", help="Train the seam-window classifiers (HOG + LBP linear SVMs).",
                              description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="model file to write (JSON)")
    p.add_argument("--frames", type=int, default=100, help="simulated training frames (0 = labels only)")
    p.add_argument("--labels", help="JSON file of technician-labelled frames")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def load_labels(path: Path) -> tuple[list, list, list[str]]:
    import cv2

    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"{path} cannot be read as JSON ({exc})") from exc
    images, points, names = [], [], []
    for k, f in enumerate(d.get("frames", [])):
        p = Path(f.get("image", ""))
        if not p.is_absolute():
            p = path.parent / p
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise InputError(f"{path}: frame {k} image {p} is missing or unreadable")
        u, v = f.get("seam_u_px"), f.get("seam_v_px")
        images.append(img)
        points.append(None if u is None or v is None else (float(u), float(v)))
        names.append(str(p))
    if not images:
        raise InputError(f"{path} lists no frames")
    return images, points, names


def run(args) -> int:
    from core.progress import Progress
    from core.seam.model_file import save_model
    from core.seam.training import WindowSet, simulated_windows, train_seam_model, windows_from_labels

    sets, settings = [], {}
    prog = Progress(lambda f, t: print(f"\r{int(f * 100):3d}% {t:60s}", end="", file=sys.stderr)) if sys.stderr.isatty() else None
    if args.frames > 0:
        ws, settings = simulated_windows(args.frames, seed=args.seed, progress=prog)
        sets.append(ws)
    if args.labels:
        images, points, names = load_labels(Path(args.labels))
        lw = windows_from_labels(images, points, seed=args.seed)
        lw.group = lw.group + 100000
        sets.append(lw)
        settings["labelled_frames"] = len(images)
        settings["labels_file"] = str(args.labels)
    if not sets:
        raise InputError("nothing to train on: give --frames > 0 or --labels FILE")
    model = train_seam_model(WindowSet.concat(sets), settings, progress=prog)
    if prog is not None:
        print(file=sys.stderr)
    save_model(args.out, model)
    rep = {"out": args.out, "positives": model.report["positives"], "negatives": model.report["negatives"],
           "held_out": model.report["held_out"]}
    if args.json:
        print(json.dumps(rep, indent=2))
    else:
        ho = model.report["held_out"]
        acc = (f"held-out accuracy HOG {ho['hog']['accuracy']:.3f}, LBP {ho['lbp']['accuracy']:.3f}" if ho else "")
        print(f"wrote {args.out}: {rep['positives']} positive / {rep['negatives']} negative windows. {acc}")
    return 0
