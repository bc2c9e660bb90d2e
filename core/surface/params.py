"""ISO 25178-2 areal parameters of a (roughness) surface: Sa Sq Sz Sp Sv Ssk Sku, Sdq, Sdr.

Definitions used (z relative to the mean height of the evaluation area, N valid points):

- Sa = mean |z|  (mean absolute height; no square root, whatever Eq. 19 of paper 000 shows)
- Sq = sqrt(mean z^2);  Sp = max z;  Sv = |min z|;  Sz = Sp + Sv
- Ssk = mean z^3 / Sq^3;  Sku = mean z^4 / Sq^4 (3 for Gaussian heights, not the excess 0)
- Sdq = sqrt(mean (dz/dx)^2 + mean (dz/dy)^2), forward differences, each direction averaged
  over its own differences.
- Sdr = (A_developed / A_projected - 1) * 100 %, A_developed by ISO 25178-2:2021 D.3 (D.15):
  each grid cell is split into two triangles along both diagonals and the two areas averaged;
  A_projected = (nx - 1)(ny - 1) dx dy.

Missing points (NaN) are left out: height parameters use the valid points, Sdq the valid
differences, Sdr the cells whose four corners are valid (area ratio over those cells).
Units: heights in mm, Sdq dimensionless (mm/mm), Sdr in percent.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from core.errors import InputError
from core.surface.heightmap import HeightMap


@dataclass(frozen=True)
class ArealParameters:
    Sa_mm: float
    Sq_mm: float
    Sz_mm: float
    Sp_mm: float
    Sv_mm: float
    Ssk: float
    Sku: float
    Sdq: float
    Sdr_percent: float
    n_points: int

    def as_um_dict(self) -> dict[str, float]:
        """Keys of the CLI report: heights in micrometres."""
        return {
            "Sa_um": self.Sa_mm * 1e3, "Sq_um": self.Sq_mm * 1e3, "Sz_um": self.Sz_mm * 1e3,
            "Sp_um": self.Sp_mm * 1e3, "Sv_um": self.Sv_mm * 1e3, "Ssk": self.Ssk, "Sku": self.Sku,
            "Sdq": self.Sdq, "Sdr_percent": self.Sdr_percent,
        }

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def height_parameters(z: np.ndarray) -> tuple[float, float, float, float, float, float, float, int]:
    """(Sa, Sq, Sz, Sp, Sv, Ssk, Sku, n) of the finite values of ``z`` (mm)."""
    v = z[np.isfinite(z)] if not np.isfinite(z).all() else z.ravel()
    n = int(v.size)
    if n < 2:
        raise InputError("the evaluation area has fewer than 2 measured points; no roughness can be computed.")
    c = v - v.mean()
    a = np.abs(c)
    c2 = c * c
    sa = float(a.mean())
    sq = float(np.sqrt(c2.mean()))
    sp = float(c.max())
    sv = float(-c.min())
    if sq > 0:
        ssk = float((c2 * c).mean() / sq**3)
        sku = float((c2 * c2).mean() / sq**4)
    else:
        ssk, sku = 0.0, 0.0
    return sa, sq, sp + sv, sp, sv, ssk, sku, n


def sdq(z: np.ndarray, dx_mm: float, dy_mm: float) -> float:
    """Root-mean-square gradient (dimensionless), forward differences, NaN differences left out."""
    gx = np.diff(z, axis=1) / dx_mm
    gy = np.diff(z, axis=0) / dy_mm
    mx = np.nanmean(gx * gx) if gx.size else 0.0
    my = np.nanmean(gy * gy) if gy.size else 0.0
    return float(np.sqrt(mx + my))


def sdr_percent(z: np.ndarray, dx_mm: float, dy_mm: float) -> float:
    """Developed interfacial area ratio (%) by the ISO 25178-2:2021 D.15 triangulation."""
    if z.shape[0] < 2 or z.shape[1] < 2:
        return 0.0
    dzx = np.diff(z, axis=1)  # (ny, nx-1)
    dzy = np.diff(z, axis=0)  # (ny-1, nx)
    xb = (dy_mm * dzx[:-1, :]) ** 2
    xt = (dy_mm * dzx[1:, :]) ** 2
    yl = (dx_mm * dzy[:, :-1]) ** 2
    yr = (dx_mm * dzy[:, 1:]) ** 2
    zz = (dx_mm * dy_mm) ** 2
    cell = 0.25 * (np.sqrt(xb + yl + zz) + np.sqrt(xb + yr + zz) + np.sqrt(xt + yr + zz) + np.sqrt(xt + yl + zz))
    ok = np.isfinite(cell)
    n = int(np.count_nonzero(ok))
    if n == 0:
        return float("nan")
    developed = float(cell[ok].sum()) if n < cell.size else float(cell.sum())
    return (developed / (n * dx_mm * dy_mm) - 1.0) * 100.0


def areal_parameters(surface: HeightMap) -> ArealParameters:
    """All parameters of the surface ``surface`` (normally the roughness surface of the datum)."""
    z = surface.z_mm
    sa, sq, sz, sp, sv, ssk, sku, n = height_parameters(z)
    return ArealParameters(
        Sa_mm=sa, Sq_mm=sq, Sz_mm=sz, Sp_mm=sp, Sv_mm=sv, Ssk=ssk, Sku=sku,
        Sdq=sdq(z, surface.dx_mm, surface.dy_mm),
        Sdr_percent=sdr_percent(z, surface.dx_mm, surface.dy_mm),
        n_points=n,
    )
