"""HeightMap: a regular grid of surface heights (mm) with its spacing.

Rows run along y (the travel direction of a scan), columns along x (across the weld).
``z_mm[i, j]`` is the height at ``x = x0_mm + j * dx_mm``, ``y = y0_mm + i * dy_mm``.
NaN marks a cell with no measurement.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class HeightMap:
    z_mm: np.ndarray
    dx_mm: float
    dy_mm: float
    x0_mm: float = 0.0
    y0_mm: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.z_mm = np.asarray(self.z_mm, np.float64)
        if self.z_mm.ndim != 2:
            raise ValueError(f"a height map is 2-D, got shape {self.z_mm.shape}")
        self.dx_mm = float(self.dx_mm)
        self.dy_mm = float(self.dy_mm)

    @property
    def shape(self) -> tuple[int, int]:
        return self.z_mm.shape  # type: ignore[return-value]

    @property
    def x_mm(self) -> np.ndarray:
        return self.x0_mm + np.arange(self.z_mm.shape[1]) * self.dx_mm

    @property
    def y_mm(self) -> np.ndarray:
        return self.y0_mm + np.arange(self.z_mm.shape[0]) * self.dy_mm

    def points(self) -> np.ndarray:
        """(N, 3) x, y, z in mm of the valid cells."""
        xx, yy = np.meshgrid(self.x_mm, self.y_mm)
        ok = np.isfinite(self.z_mm)
        return np.column_stack([xx[ok], yy[ok], self.z_mm[ok]])
