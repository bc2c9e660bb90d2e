"""``weldscope roughness MAP.(npy|csv|x3p) [--spacing-mm S] [--cutoff-mm 0.8] [--json]``.

Reads a height map (heights in mm, rows along y), computes the 2-D Gaussian datum (edge: crop,
paper 000 Eq. 4), the ISO 25178 parameters of the roughness surface, the dynamic texture
coarseness (F_crs, px^2.5) and the Tamura coarseness (px). ``--json`` prints the keys
Sa_um Sq_um Sz_um Sp_um Sv_um Ssk Sku Sdq Sdr_percent dtc tamura and ``warnings`` (a list of
sentences, empty when the map looks sane).

Sanity checks (``check_figures``), each a warning on stderr and in ``warnings``:

- a flat roughness surface (Sq below 1 pm): Ssk and Sku are 0/0 and DTC / Tamura have no
  texture to measure, so they are reported as null (JSON) / "undefined", never as numbers;
- heights that look like um or nm rather than mm: Sa above 1 mm (beyond the coarsest
  comparison grade, Ra 800 um; the message adds when Sz also exceeds the evaluated map's
  width), or every height a whole number (typical of um / nm counts);
- slopes steeper than a laser scanner measures: Sdq above 1 (rms slope over 45 deg), typical of
  heights in um read as mm or of a spacing too small;
- heights that look like metres: Sa below 1 nm.
"""
from __future__ import annotations

import json
import math
import sys

import numpy as np

JSON_KEYS = ("Sa_um", "Sq_um", "Sz_um", "Sp_um", "Sv_um", "Ssk", "Sku", "Sdq", "Sdr_percent", "dtc", "tamura")

#: Sq of the roughness surface below this (mm) = flat: no texture at all (1 pm, far below any instrument).
FLAT_SQ_MM = 1e-9
#: Sa above this (mm) is beyond the coarsest comparison grade (Ra 800 um): heights probably not in mm.
MAX_SA_MM = 1.0
#: Sa below this (mm) is below what any instrument resolves (1 nm): heights probably in metres.
MIN_SA_MM = 1e-6
#: Sdq above this (rms slope > 45 deg) is steeper than a laser triangulation scanner measures.
MAX_SDQ = 1.0
#: Keys that are undefined (null) on a flat roughness surface.
UNDEFINED_WHEN_FLAT = ("Ssk", "Sku", "dtc", "tamura")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "roughness", help="Areal roughness (ISO 25178) and texture coarseness of a height map.",
        description="Areal roughness of a height map: 2-D Gaussian datum, Sa Sq Sz Sp Sv Ssk Sku Sdq Sdr, "
                    "dynamic texture coarseness (DTC) and Tamura coarseness. Heights in the file are mm, rows along y. "
                    "Warns when the heights or the spacing look wrong (um or nm read as mm, a flat map).")
    p.add_argument("map", metavar="MAP", help="height map: .npy (spacing in MAP.json or --spacing-mm), .csv or .x3p")
    p.add_argument("--spacing-mm", type=float, default=None, help="point spacing in mm (both directions) if the file has none")
    p.add_argument("--cutoff-mm", type=float, default=0.8, help="Gaussian cut-off wavelength in mm (default 0.8)")
    p.add_argument("--json", action="store_true", help="print the figures as JSON (with a 'warnings' list)")
    p.set_defaults(func=run)


def check_figures(figures: dict, z_mm: np.ndarray, evaluated_mm: tuple[float, float]) -> tuple[dict, list[str]]:
    """Sanity checks of a roughness report (see the module docstring).

    Args:
        figures: the JSON figures (heights in um, ``JSON_KEYS``).
        z_mm: the height map as read (mm, NaN = missing).
        evaluated_mm: (width along x, length along y) of the evaluated (cropped) area, mm.
    Returns:
        (figures with undefined values set to None and -0.0 made 0.0, warnings).
    """
    out = {k: (None if v is None or (isinstance(v, float) and not math.isfinite(v)) else v + 0.0)
           for k, v in figures.items()}
    warnings: list[str] = []
    sa_mm, sq_mm, sz_mm = (figures[k] * 1e-3 for k in ("Sa_um", "Sq_um", "Sz_um"))
    finite = z_mm[np.isfinite(z_mm)]
    scale = float(np.abs(finite).max()) if finite.size else 0.0
    if not (sq_mm > max(FLAT_SQ_MM, 1e-12 * scale)):
        for k in UNDEFINED_WHEN_FLAT:
            out[k] = None
        warnings.append(f"the roughness surface is flat (Sq = {sq_mm * 1e3:.3g} um): Ssk and Sku are undefined (0/0) "
                        "and DTC and Tamura have no texture to measure, so they are reported as null. "
                        "Is this the right map (a constant or filled map)?")
        return out, warnings
    unit_hints = []
    if sa_mm > MAX_SA_MM:
        unit_hints.append(f"Sa = {sa_mm:.3g} mm is beyond the coarsest comparison grade (Ra 800 um)")
    if sa_mm > MAX_SA_MM and sz_mm > min(evaluated_mm):
        unit_hints.append(f"its roughness height Sz = {sz_mm:.3g} mm exceeds the evaluated area "
                          f"({evaluated_mm[0]:.3g} x {evaluated_mm[1]:.3g} mm)")
    if finite.size and np.array_equal(finite, np.round(finite)) and np.ptp(finite) > 0:
        unit_hints.append("every height is a whole number, typical of um or nm counts")
    if unit_hints:
        warnings.append("the heights look like um or nm rather than mm: " + "; ".join(unit_hints)
                        + f". If the file holds um, Sa would be {sa_mm:.3g} um; convert the map to mm "
                          "(divide by 1000 for um) and run again.")
    sdq = figures["Sdq"]
    if sdq > MAX_SDQ:
        warnings.append(f"Sdq = {sdq:.3g} (rms slope {math.degrees(math.atan(sdq)):.0f} deg) is steeper than a "
                        "laser scanner measures (Sdq > 1, 45 deg), typical of heights in um read as mm or of a "
                        "spacing that is too small; check the height units and the spacing (--spacing-mm or the "
                        "side file).")
    if 0 < sa_mm < MIN_SA_MM:
        warnings.append(f"Sa = {sa_mm * 1e6:.3g} nm is below what any instrument resolves: are the heights in "
                        "metres? Convert the map to mm (multiply metres by 1000) and run again.")
    return out, warnings


def _fmt(v, fmt: str, unit: str = "") -> str:
    return f"{'undefined':>10s}" if v is None else f"{v:{fmt}}{unit}"


def run(args) -> int:
    from core.io.heightmap_files import read_heightmap
    from core.surface.analysis import analyse_map

    hm = read_heightmap(args.map, spacing_mm=args.spacing_mm)
    rep = analyse_map(hm, cutoff_mm=args.cutoff_mm, source=str(args.map))
    d = rep.as_json()
    s = d["settings"]
    ny, nx = s["evaluated_shape"]
    area = ((nx - 1) * s["dx_mm"], (ny - 1) * s["dy_mm"])
    figures, warnings = check_figures({k: d[k] for k in JSON_KEYS}, hm.z_mm, area)
    for w in warnings:
        print(f"warning: {args.map}: {w}", file=sys.stderr)
    if args.json:
        print(json.dumps({**figures, "warnings": warnings}, indent=2))
        return 0
    print(f"{args.map}: {hm.shape[1]} x {hm.shape[0]} points, spacing {hm.dx_mm:g} x {hm.dy_mm:g} mm")
    print(f"datum: Gaussian, cut-off {s['cutoff_x_mm']:g} mm, edges cropped by {s['margin_px'][1]} / {s['margin_px'][0]} points "
          f"(x / y); evaluated {nx} x {ny} points")
    for k in ("Sa_um", "Sq_um", "Sz_um", "Sp_um", "Sv_um"):
        print(f"  {k[:2]:<4} {_fmt(figures[k], '10.3f', ' um')}")
    print(f"  Ssk  {_fmt(figures['Ssk'], '10.4f')}\n  Sku  {_fmt(figures['Sku'], '10.4f')}\n"
          f"  Sdq  {_fmt(figures['Sdq'], '10.4f')}\n  Sdr  {_fmt(figures['Sdr_percent'], '10.4f', ' %')}")
    print(f"  DTC F_crs  {_fmt(figures['dtc'], '10.2f', ' ' + s['dtc_unit'])} (Lmax {s['dtc_lmax']}, gamma {s['dtc_gamma']:g})")
    print(f"  Tamura     {_fmt(figures['tamura'], '10.3f', ' px')}")
    if any(figures[k] is None for k in JSON_KEYS):
        print("  (undefined: see the warning above)")
    return 0
