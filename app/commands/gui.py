"""``weldscope gui [--source SPEC] [--scene NAME]``: open the main window (the default command)."""
from __future__ import annotations

import argparse


def source_spec(source: str | None, scene: str | None) -> str | None:
    """The source spec from --source / --scene (None: the last one used, else the simulated cell)."""
    if scene:
        return f"sim:{scene}"
    return source or None


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "gui", help="open the Weldscope window (default)",
        description="Open the Weldscope main window. Without options it opens the last source used, "
                    "or the simulated cell.")
    p.add_argument("--source", metavar="SPEC",
                   help="frame source: sim (simulated cell), sim:SCENE, replay:DIR, camera:N or camera:URL")
    p.add_argument("--scene", metavar="NAME", help="simulated scene to open (same as --source sim:NAME)")
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    from app.main_window import run_gui

    return run_gui(source_spec(args.source, args.scene))
