"""``weldscope info DIR``: describe a recording."""
from __future__ import annotations

import json


def register(subparsers) -> None:
    p = subparsers.add_parser("info", help="Describe a recording folder.")
    p.add_argument("folder")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from core.io.recording import describe

    d = describe(args.folder)
    if args.json:
        print(json.dumps(d, indent=2))
        return 0
    img = d["image"] or {}
    print(f"recording   {d['folder']}")
    print(f"source      {d['source']}   created {d['created']}")
    print(f"frames      {d['frames']}   duration {d['duration_s']:.2f} s   rate {d['fps'] or '-'} fps")
    if img:
        print(f"images      {img.get('width')}x{img.get('height')} px, {img.get('channels')} channel(s), {img.get('dtype')}"
              + ("  (stereo pairs)" if d["stereo"] else ""))
    else:
        print("images      none")
    if d["event_streams"]:
        print(f"events      {', '.join(d['event_streams'])}")
    print(f"closed      {'yes' if d['closed'] else 'no'}")
    for w in d["warnings"]:
        print(f"warning     {w}")
    return 0
