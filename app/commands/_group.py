"""Shared helper: a command group whose members are discovered from sibling modules."""
from __future__ import annotations

import importlib
import pkgutil


def register_group(subparsers, name: str, help_text: str, hook: str, prefix: str) -> None:
    """Add ``weldscope NAME ...``; modules ``app/commands/PREFIX*.py`` define ``HOOK(sub)``."""
    parser = subparsers.add_parser(name, help=help_text, description=help_text)
    sub = parser.add_subparsers(dest=f"{name}_kind", metavar="KIND")
    parser.set_defaults(func=lambda args: (parser.print_help(), 1)[1])
    import app.commands as pkg

    for mod in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if mod.name.startswith(prefix):
            module = importlib.import_module(f"app.commands.{mod.name}")
            fn = getattr(module, hook, None)
            if fn is not None:
                fn(sub)
