"""``weldscope review list|show|import``: stored sessions and scan sessions from the command line.

    weldscope review list [--json] [--kind KIND]
    weldscope review show FOLDER [--json]
    weldscope review import MAP.(npy|csv|x3p) [--spacing-mm S] [--cutoff-mm 0.8] --out FOLDER [--json] [--no-index]

``list``: what the Review workspace lists (catalog entries, recordings under
``<data_dir>/recordings``, scan sessions under ``<data_dir>/scans``) with kind, path, status and
summary. ``show``: a scan session's manifest and report (and any missing or damaged part; exit
code 1 when the session is incomplete). ``import``: a height-map file as a new scan session with
its report, indexed in the catalog. The data folder is ``$WELDSCOPE_DATA_DIR`` or the platform's
(``--data-dir`` overrides). Format: docs/scan-format.md.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("review", help="List stored sessions, show or import scan sessions.",
                              description="Stored sessions (recordings, scans) and scan sessions: list, show, import.")
    p.add_argument("--data-dir", default=None, help="data folder (default: $WELDSCOPE_DATA_DIR or the platform's)")
    sub = p.add_subparsers(dest="review_command", metavar="ACTION")
    p.set_defaults(func=lambda args: (p.print_help(), 1)[1])

    ls = sub.add_parser("list", help="catalog entries, recordings and scan sessions, newest first")
    ls.add_argument("--kind", default=None, help="only this kind (recording, scan, ...)")
    ls.add_argument("--json", action="store_true", help="print JSON")
    ls.set_defaults(func=run_list)

    sh = sub.add_parser("show", help="a scan session's manifest and report")
    sh.add_argument("folder", metavar="FOLDER")
    sh.add_argument("--json", action="store_true", help="print JSON: {manifest, report, problems}")
    sh.set_defaults(func=run_show)

    im = sub.add_parser("import", help="a height map (.npy/.csv/.x3p) as a new, analysed scan session")
    im.add_argument("map", metavar="MAP", help="height map: .npy (spacing in MAP.json or --spacing-mm), .csv or .x3p")
    im.add_argument("--spacing-mm", type=float, default=None, help="point spacing in mm if the file has none")
    im.add_argument("--cutoff-mm", type=float, default=0.8, help="Gaussian cut-off wavelength in mm (default 0.8)")
    im.add_argument("--out", required=True, metavar="FOLDER", help="the new scan session folder (must not exist or be empty)")
    im.add_argument("--no-index", action="store_true", help="do not add it to the session catalog")
    im.add_argument("--json", action="store_true", help="print the new session's manifest and report as JSON")
    im.set_defaults(func=run_import)


def _data_dir(args) -> Path:
    if getattr(args, "data_dir", None):
        p = Path(args.data_dir)
        p.mkdir(parents=True, exist_ok=True)
        return p
    from app.settings import data_dir

    return data_dir()


def run_list(args) -> int:
    from app.review.sessions import list_sessions
    from core.io.catalog import CATALOG_FILENAME

    d = _data_dir(args)
    rows = list_sessions(d / "recordings", d / CATALOG_FILENAME, d / "scans")
    if args.kind:
        rows = [r for r in rows if r.kind == args.kind]
    out = [{"kind": r.kind, "path": r.path, "created": r.created, "status": r.status, "source": r.source,
            "indexed": r.indexed, "frames": r.frames, "duration_s": r.duration_s,
            "summary": r.summary_text or (f"{r.frames} frames" if r.frames is not None else ""),
            "details": r.summary} for r in rows]
    if args.json:
        print(json.dumps(out, indent=2, default=str))
        return 0
    if not out:
        print(f"no stored sessions in {d}")
        return 0
    print(f"{len(out)} session{'s' if len(out) != 1 else ''} in {d}")
    for o in out:
        created = (o["created"] or "").replace("T", " ").split("+")[0]
        print(f"{created:19}  {o['kind']:9}  {o['status']:10}  {o['summary'] or '-':38}  {o['path']}")
    return 0


def _print_session(s) -> None:
    m, rep = s.manifest, s.report
    print(f"scan session  {s.folder}")
    print(f"summary       {s.summary}")
    print(f"source        {m.get('source') or '-'}   created {m.get('created') or '-'}")
    print(f"frame         {m.get('frame') or '-'} ({m.get('frame_description') or ''}), units {m.get('units') or '-'}")
    c = m.get("counts") or {}
    if c:
        pts = (f"{c['points']} points ({c.get('repaired_points') or 0} repaired)" if c.get("points")
               else "no point cloud")
        print(f"counts        {pts}, height map {c.get('heightmap_rows')} x {c.get('heightmap_cols')} "
              f"({c.get('heightmap_valid')} measured"
              + (f", {c['repaired_cells']} repaired)" if c.get("repaired_cells") is not None else ")"))
    hm = m.get("heightmap") or {}
    if hm:
        print(f"height map    spacing {hm.get('dx_mm'):g} x {hm.get('dy_mm'):g} mm, "
              f"{hm.get('length_mm', 0):.2f} mm along y x {hm.get('width_mm', 0):.2f} mm")
    for k, v in (m.get("calibrations") or {}).items():
        print(f"calibration   {k}: {v}")
    if rep:
        f = rep.get("figures") or {}

        def num(key: str, fmt: str) -> str:
            v = f.get(key)
            return "-" if v is None else format(v, fmt)

        print(f"report        cut-off {rep.get('cutoff_mm'):g} mm, {100 * (rep.get('valid_fraction') or 0):.1f} % measured")
        for key in ("Sa_um", "Sq_um", "Sz_um", "Sp_um", "Sv_um"):
            print(f"  {key[:2]:<10} {num(key, '10.3f')} um")
        print(f"  {'Ssk':<10} {num('Ssk', '10.4f')}\n  {'Sku':<10} {num('Sku', '10.4f')}\n"
              f"  {'Sdq':<10} {num('Sdq', '10.4f')}\n  {'Sdr':<10} {num('Sdr_percent', '10.4f')} %")
        print(f"  {'DTC F_crs':<10} {num('dtc', '10.2f')} {(rep.get('units') or {}).get('dtc', '')}")
        print(f"  {'Tamura':<10} {num('tamura', '10.3f')} px")
        print(f"grade         {rep.get('grade') or 'not graded'}"
              + (f" ({rep['grade_basis']})" if rep.get("grade_basis") else ""))
        note = (rep.get("grading") or {}).get("note")
        if note:
            print(f"              {note}")
        segs = rep.get("segments") or []
        if segs:
            print(f"segments      {len(segs)} of {rep.get('segment_mm', 5):g} mm")
            for sg in segs:
                sa = sg.get("Sa_um")
                dt = sg.get("dtc")
                print(f"  {sg['index'] + 1:3d}  {sg['y0_mm']:7.2f} - {sg['y1_mm']:7.2f} mm   Sa "
                      f"{'-' if sa is None else format(sa, '8.2f')} um   DTC {'-' if dt is None else format(dt, '7.1f')}   "
                      f"{sg.get('grade') or 'not graded'}")
    else:
        print("report        none (not analysed)")


def run_show(args) -> int:
    from core.io.scan_session import open_scan_session

    s = open_scan_session(args.folder)
    if args.json:
        print(json.dumps({"folder": str(s.folder), "summary": s.summary, "manifest": s.manifest, "report": s.report,
                          "problems": s.problems, "can_show": s.can_show()}, indent=2, default=str))
    else:
        _print_session(s)
    if s.problems:
        print(f"weldscope review show: {s.problem_text()}", file=sys.stderr)
        return 1
    return 0


def run_import(args) -> int:
    from core.io.catalog import open_catalog
    from core.io.scan_session import import_heightmap_file

    catalog = None if args.no_index else open_catalog(_data_dir(args))
    s = import_heightmap_file(args.map, args.out, spacing_mm=args.spacing_mm, cutoff_mm=args.cutoff_mm, catalog=catalog)
    if args.json:
        print(json.dumps({"folder": str(s.folder), "summary": s.summary, "manifest": s.manifest, "report": s.report,
                          "indexed": catalog is not None}, indent=2, default=str))
        return 0
    print(f"scan session {s.folder}: {s.summary}" + ("" if catalog is None else f" (indexed in {catalog.path})"))
    return 0
