"""One call from a height map to its roughness report: datum, areal parameters, DTC, Tamura.

This is what ``weldscope roughness`` prints and what the GUI shows for a whole map; the segment
analysis along a weld (``core.surface.segments``) uses the same pieces per segment.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.progress import Progress, report
from core.surface.datum import DEFAULT_CUTOFF_MM, DatumResult, gaussian_datum
from core.surface.dtc import DEFAULT_GAMMA, DEFAULT_LMAX, DTCResult, dtc
from core.surface.heightmap import HeightMap
from core.surface.params import ArealParameters, areal_parameters
from core.surface.tamura import TamuraResult, tamura_coarseness


@dataclass
class SurfaceReport:
    parameters: ArealParameters
    dtc: DTCResult
    tamura: TamuraResult
    datum: DatumResult

    def as_json(self) -> dict:
        """The keys of ``weldscope roughness --json`` (heights in um), plus the settings used."""
        d = self.parameters.as_um_dict()
        d["dtc"] = self.dtc.f_crs
        d["tamura"] = self.tamura.f_crs
        d["settings"] = {
            "cutoff_x_mm": self.datum.cutoff_x_mm, "cutoff_y_mm": self.datum.cutoff_y_mm, "edge": self.datum.edge,
            "margin_px": list(self.datum.margin_px), "dx_mm": self.datum.roughness.dx_mm,
            "dy_mm": self.datum.roughness.dy_mm, "evaluated_shape": list(self.datum.roughness.shape),
            "dtc_lmax": self.dtc.lmax, "dtc_gamma": self.dtc.gamma, "dtc_unit": f"px^{self.dtc.gamma:g}",
            "tamura_lmax": self.tamura.lmax, "tamura_unit": "px",
        }
        return d


def analyse_map(
    hm: HeightMap,
    cutoff_mm: float = DEFAULT_CUTOFF_MM,
    edge: str = "crop",
    lmax: int = DEFAULT_LMAX,
    gamma: float = DEFAULT_GAMMA,
    nan_policy: str = "raise",
    source: str = "the height map",
    progress: Progress | None = None,
) -> SurfaceReport:
    """Gaussian datum (cut-off ``cutoff_mm`` both ways), ISO 25178 parameters, DTC and Tamura of ``hm``.

    DTC and Tamura run on the roughness surface (heights in um as the "image"; both are
    invariant to that scale).
    """
    report(progress, 0.0, "datum")
    d = gaussian_datum(hm, cutoff_mm, edge=edge, nan_policy=nan_policy, source=source)
    report(progress, 0.3, "areal parameters")
    p = areal_parameters(d.roughness)
    report(progress, 0.5, "texture coarseness")
    r_um = d.roughness.z_mm * 1e3
    dt = dtc(r_um, lmax=lmax, gamma=gamma)
    report(progress, 0.8, "Tamura coarseness")
    ta = tamura_coarseness(r_um)
    report(progress, 1.0, "done")
    return SurfaceReport(parameters=p, dtc=dt, tamura=ta, datum=d)


def finite_fraction(z: np.ndarray) -> float:
    return float(np.isfinite(z).mean()) if z.size else 0.0
