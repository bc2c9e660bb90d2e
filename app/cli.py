"""The ``weldscope`` command line: one implementation shared with the GUI.

Sub-commands live in ``app/commands/<name>.py``; each module defines
``register(subparsers) -> None`` which adds its parser(s) and sets ``func`` to a handler
``handler(args) -> int``. Adding a command is adding a module. ``weldscope`` with no
sub-command opens the GUI.

Errors meant for the user (``core.errors.WeldscopeError``) go to stderr with their exit code.
"""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from core.errors import WeldscopeError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="weldscope",
        description="Weldscope: calibration and inspection for welding-robot vision cells.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    import app.commands as pkg

    for mod in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"app.commands.{mod.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not argv:
        argv = ["gui"]
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    try:
        return int(args.func(args) or 0)
    except WeldscopeError as exc:
        print(f"weldscope {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except OSError as exc:  # a path that cannot be read or written: say which, no traceback
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        print(f"weldscope {args.command}: error: {exc.strerror or exc}{where}. Check the path and its permissions.",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
