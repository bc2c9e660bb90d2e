"""``weldscope roughness MAP.(npy|csv|x3p) [--spacing-mm S] [--cutoff-mm 0.8] [--json]``.

Reads a height map (heights in mm, rows along y), computes the 2-D Gaussian datum (edge: crop,
paper 000 Eq. 4), the ISO 25178 parameters of the roughness surface, the dynamic texture
coarseness (F_crs, px^2.5) and the Tamura coarseness (px). ``--json`` prints exactly the keys
Sa_um Sq_um Sz_um Sp_um Sv_um Ssk Sku Sdq Sdr_percent dtc tamura.
"""
from __future__ import annotations

import json

JSON_KEYS = ("Sa_um", "Sq_um", "Sz_um", "Sp_um", "Sv_um", "Ssk", "Sku", "Sdq", "Sdr_percent", "dtc", "tamura")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "roughness", help="Areal roughness (ISO 25178) and texture coarseness of a height map.",
        description="Areal roughness of a height map: 2-D Gaussian datum, Sa Sq Sz Sp Sv Ssk Sku Sdq Sdr, "
                    "dynamic texture coarseness (DTC) and Tamura coarseness. Heights in the file are mm, rows along y.")
    p.add_argument("map", metavar="MAP", help="height map: .npy (spacing in MAP.json or --spacing-mm), .csv or .x3p")
    p.add_argument("--spacing-mm", type=float, default=None, help="point spacing in mm (both directions) if the file has none")
    p.add_argument("--cutoff-mm", type=float, default=0.8, help="Gaussian cut-off wavelength in mm (default 0.8)")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from core.io.heightmap_files import read_heightmap
    from core.surface.analysis import analyse_map

    hm = read_heightmap(args.map, spacing_mm=args.spacing_mm)
    rep = analyse_map(hm, cutoff_mm=args.cutoff_mm, source=str(args.map))
    d = rep.as_json()
    if args.json:
        print(json.dumps({k: d[k] for k in JSON_KEYS}, indent=2))
        return 0
    s = d["settings"]
    print(f"{args.map}: {hm.shape[1]} x {hm.shape[0]} points, spacing {hm.dx_mm:g} x {hm.dy_mm:g} mm")
    print(f"datum: Gaussian, cut-off {s['cutoff_x_mm']:g} mm, edges cropped by {s['margin_px'][1]} / {s['margin_px'][0]} points "
          f"(x / y); evaluated {s['evaluated_shape'][1]} x {s['evaluated_shape'][0]} points")
    for k in ("Sa_um", "Sq_um", "Sz_um", "Sp_um", "Sv_um"):
        print(f"  {k[:2]:<4} {d[k]:10.3f} um")
    print(f"  Ssk  {d['Ssk']:10.4f}\n  Sku  {d['Sku']:10.4f}\n  Sdq  {d['Sdq']:10.4f}\n  Sdr  {d['Sdr_percent']:10.4f} %")
    print(f"  DTC F_crs  {d['dtc']:10.2f} {s['dtc_unit']} (Lmax {s['dtc_lmax']}, gamma {s['dtc_gamma']:g})")
    print(f"  Tamura     {d['tamura']:10.3f} px")
    return 0
