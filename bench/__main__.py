"""Benchmark runner: ``python -m bench NAME [args]`` or ``python -m bench all``.

Each benchmark is a module ``bench/<name>.py`` (dashes in NAME map to underscores) with
``main(argv: list[str]) -> int``. It prints its accuracy and speed figures next to the paper's
figure, as ratios against a simple baseline measured in the same run.
"""
from __future__ import annotations

import importlib
import pkgutil
import sys


def _names() -> list[str]:
    import bench

    return sorted(m.name for m in pkgutil.iter_modules(bench.__path__) if not m.name.startswith("_"))


def main(argv: list[str]) -> int:
    names = _names()
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: python -m bench NAME [args] | all\nbenchmarks: " + ", ".join(n.replace("_", "-") for n in names))
        return 0 if argv else 1
    name = argv[0].replace("-", "_")
    if name == "all":
        rc = 0
        for n in names:
            print(f"\n===== bench {n.replace('_', '-')} =====", flush=True)
            rc |= importlib.import_module(f"bench.{n}").main([])
        return rc
    if name not in names:
        print(f"unknown benchmark '{argv[0]}'; known: {', '.join(n.replace('_', '-') for n in names)}", file=sys.stderr)
        return 2
    return int(importlib.import_module(f"bench.{name}").main(argv[1:]) or 0)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
