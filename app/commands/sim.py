"""``weldscope sim SCENE --out DIR``: write a simulated recording with its ground truth."""
from __future__ import annotations

import sys
import time

from core.errors import InputError


def register(subparsers) -> None:
    p = subparsers.add_parser("sim", help="Write a simulated recording (frames + ground truth) to a folder.",
                              description="Render a simulated scene into a recording folder. Ground truth is in "
                                          "each frame's metadata ('truth'). Scenes: see --list.")
    p.add_argument("scene", nargs="?", default="cell", help="scene name (default: cell)")
    p.add_argument("--out", help="new recording folder")
    p.add_argument("--frames", type=int, default=None, help="number of frames (default: the scene's own length, max 500)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--list", action="store_true", help="list the available scenes and exit")
    p.set_defaults(func=run)


def run(args) -> int:
    from core.io.recording import RecordingWriter
    from core.sim.scenes import available_scenes
    from core.sources import SimulatedSource

    if args.list:
        for name, desc in available_scenes().items():
            print(f"{name:16s} {desc}")
        return 0
    if not args.out:
        raise InputError("--out DIR is required (a new folder for the recording)")
    if args.frames is not None and args.frames < 1:
        raise InputError(f"--frames must be at least 1 (got {args.frames})")
    src = SimulatedSource(args.scene, realtime=False, seed=args.seed)
    n = args.frames
    if n is None:
        n = min(getattr(src.scene, "n_frames", None) or 100, 500)
    src.frames = n
    t0 = time.perf_counter()
    with RecordingWriter(args.out, src.name, {"scene": args.scene, "seed": args.seed, "fps": src.nominal_fps}) as rec:
        for frame in src:
            rec.append(frame)
            if sys.stderr.isatty():
                print(f"\r{frame.index + 1}/{n} frames", end="", file=sys.stderr)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    print(f"wrote {rec.count} frames of scene '{args.scene}' to {args.out} in {time.perf_counter() - t0:.1f} s")
    return 0
