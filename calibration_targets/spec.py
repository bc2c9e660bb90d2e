"""Calibration target definitions: what is printed, and where its points are (board frame, mm).

Board frame: origin at the first inner corner (chessboard, ChArUco) or the first circle centre
(circle grids), +x along the columns, +y along the rows, z = 0 on the printed surface and +z
into the board (away from a viewer who sees it non-mirrored). All lengths are in mm.

Counting rule, the same for every kind: ``cols`` x ``rows`` is the number of points the
detector finds, i.e. **inner corners** for chessboards and ChArUco boards (a 9 x 6 board has
10 x 7 squares), and circles for circle grids.

Kinds:
- ``chessboard``: (cols+1) x (rows+1) squares of ``square_mm``; the top-left square is black.
- ``charuco``: the same chessboard, with ArUco markers of ``marker_mm`` (black border
  included) from ``aruco_dict`` in the white squares, laid out exactly as OpenCV's
  ``cv2.aruco.CharucoBoard((cols+1, rows+1), ...)`` (marker ids from ``first_marker_id``).
- ``circles``: symmetric grid of black dots, centre spacing ``spacing_mm`` in x and y.
- ``acircles``: OpenCV's asymmetric grid: ``cols`` dots per row, ``rows`` rows; dot (c, r) sits
  at ((2c + r mod 2) * spacing_mm, r * spacing_mm), so dots in a row are 2 * spacing_mm apart
  and rows are spacing_mm apart (OpenCV's "squareSize" convention).

A definition file is small JSON: ``{"schema_version": 1, "kind": ..., "cols": ..., ...}``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from calibration_targets.definition_file import (SCHEMA_VERSION, build_definition, find_definition, read_definition,
                                               save_definition)
from core.errors import InputError

KINDS = ("chessboard", "charuco", "circles", "acircles")
TARGETS_DIR = Path(__file__).resolve().parent

#: ArUco dictionaries accepted by name (the cv2.aruco.DICT_* constants).
ARUCO_DICTS = (
    "DICT_4X4_50", "DICT_4X4_100", "DICT_4X4_250", "DICT_4X4_1000",
    "DICT_5X5_50", "DICT_5X5_100", "DICT_5X5_250", "DICT_5X5_1000",
    "DICT_6X6_50", "DICT_6X6_100", "DICT_6X6_250", "DICT_6X6_1000",
    "DICT_7X7_50", "DICT_7X7_100", "DICT_7X7_250", "DICT_7X7_1000",
    "DICT_ARUCO_ORIGINAL",
)


@dataclass(frozen=True)
class TargetSpec:
    """One calibration target (see the module docstring for the frame and the counting rule).

    Attributes:
        kind: "chessboard", "charuco", "circles" or "acircles".
        cols, rows: detected points per row / number of rows (inner corners or circles).
        square_mm: chessboard / ChArUco square side (mm).
        spacing_mm: circle-grid spacing (mm), see the module docstring for ``acircles``.
        marker_mm: ChArUco marker side including its black border (mm).
        aruco_dict: ChArUco dictionary name, e.g. "DICT_5X5_100".
        first_marker_id: id of the first ChArUco marker (boards can share a dictionary).
        circle_diameter_mm: printed dot diameter (mm); 0 means half the distance between
            neighbouring dots (see ``dot_diameter_mm``).
        margin_mm: white quiet zone printed around the pattern; 0 means one square / spacing.
        name: short identifier (the definition file's stem for the standard ones).
        description: free text printed on the target label.
    """

    kind: str
    cols: int
    rows: int
    square_mm: float = 0.0
    spacing_mm: float = 0.0
    marker_mm: float = 0.0
    aruco_dict: str = "DICT_5X5_100"
    first_marker_id: int = 0
    circle_diameter_mm: float = 0.0
    margin_mm: float = 0.0
    name: str = ""
    description: str = ""

    def __post_init__(self) -> None:
        self.validate()

    # ------------------------------------------------------------------ checks
    def validate(self) -> None:
        """Raise InputError with a plain message when the definition is not printable."""
        if self.kind not in KINDS:
            raise InputError(f"Unknown target kind '{self.kind}'. Use one of: {', '.join(KINDS)}.")
        if int(self.cols) < 2 or int(self.rows) < 2:
            raise InputError(
                f"A {self.kind} target needs at least 2 x 2 points; got {self.cols} x {self.rows}. "
                + ("Count the inner corners (where four squares meet), not the squares."
                   if self.kind in ("chessboard", "charuco") else "Count the circles.")
            )
        if self.kind in ("chessboard", "charuco") and not self.square_mm > 0:
            raise InputError(f"A {self.kind} target needs square_mm > 0 (the side of one square in mm).")
        if self.kind in ("circles", "acircles") and not self.spacing_mm > 0:
            raise InputError(f"A {self.kind} target needs spacing_mm > 0 (the circle spacing in mm).")
        if self.kind == "charuco":
            if not 0 < self.marker_mm < self.square_mm:
                raise InputError(
                    f"A ChArUco marker must be smaller than its square: marker_mm {self.marker_mm} "
                    f"vs square_mm {self.square_mm}. A common choice is marker = 0.7 x square."
                )
            if self.aruco_dict not in ARUCO_DICTS:
                raise InputError(f"Unknown ArUco dictionary '{self.aruco_dict}'. Use one of: {', '.join(ARUCO_DICTS)}.")
            n_markers = self.n_markers
            capacity = _dict_size(self.aruco_dict)
            if self.first_marker_id + n_markers > capacity:
                raise InputError(
                    f"The ChArUco board needs {n_markers} markers from id {self.first_marker_id} but "
                    f"{self.aruco_dict} has only {capacity}. Choose a larger dictionary or a smaller board."
                )
        if self.kind in ("circles", "acircles") and self.dot_diameter_mm >= self.nearest_dot_mm:
            raise InputError(
                f"Circle diameter {self.dot_diameter_mm} mm is not smaller than the dot distance "
                f"{self.nearest_dot_mm:.3g} mm; the dots would touch."
            )

    # ------------------------------------------------------------------ geometry
    @property
    def n_points(self) -> int:
        return int(self.cols) * int(self.rows)

    @property
    def pattern_size(self) -> tuple[int, int]:
        """(cols, rows) as OpenCV's detectors take it (points per row, rows)."""
        return (int(self.cols), int(self.rows))

    @property
    def squares(self) -> tuple[int, int]:
        """Squares along x and y for chessboard / ChArUco (inner corners + 1)."""
        return (int(self.cols) + 1, int(self.rows) + 1)

    @property
    def n_markers(self) -> int:
        """ChArUco: markers sit in the white squares (half of them, rounded down)."""
        sx, sy = self.squares
        return (sx * sy) // 2

    @property
    def pitch_mm(self) -> float:
        """Square side or circle spacing (mm)."""
        return float(self.square_mm if self.kind in ("chessboard", "charuco") else self.spacing_mm)

    @property
    def nearest_dot_mm(self) -> float:
        """Distance between neighbouring dots (mm) of a circle grid."""
        return float(self.spacing_mm * (np.sqrt(2.0) if self.kind == "acircles" else 1.0))

    @property
    def dot_diameter_mm(self) -> float:
        """Printed dot diameter (mm): the explicit value, else half the neighbour distance."""
        if self.circle_diameter_mm > 0:
            return float(self.circle_diameter_mm)
        return 0.5 * self.nearest_dot_mm

    @property
    def quiet_mm(self) -> float:
        """White margin printed around the pattern (mm)."""
        return float(self.margin_mm) if self.margin_mm > 0 else self.pitch_mm

    def object_points(self) -> np.ndarray:
        """Detected points in the board frame, (cols*rows, 3) float64 mm, row-major (x fastest)."""
        c, r = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        c, r = c.ravel().astype(float), r.ravel().astype(float)
        if self.kind == "acircles":
            x, y = (2 * c + (r % 2)) * self.spacing_mm, r * self.spacing_mm
        else:
            x, y = c * self.pitch_mm, r * self.pitch_mm
        return np.column_stack([x, y, np.zeros_like(x)])

    def pattern_extent_mm(self) -> tuple[float, float, float, float]:
        """Printed pattern (xmin, ymin, xmax, ymax) in the board frame (mm), without margin."""
        if self.kind in ("chessboard", "charuco"):
            s = self.square_mm
            return (-s, -s, self.cols * s, self.rows * s)
        p = self.object_points()
        r = self.dot_diameter_mm / 2
        return (float(p[:, 0].min() - r), float(p[:, 1].min() - r), float(p[:, 0].max() + r), float(p[:, 1].max() + r))

    def sheet_extent_mm(self) -> tuple[float, float, float, float]:
        """Printed sheet (pattern + white margin) (xmin, ymin, xmax, ymax) in the board frame (mm)."""
        x0, y0, x1, y1 = self.pattern_extent_mm()
        m = self.quiet_mm
        return (x0 - m, y0 - m, x1 + m, y1 + m)

    def outline_points(self) -> np.ndarray:
        """Corners of the printed pattern (4, 3) in the board frame (mm), for visibility checks."""
        x0, y0, x1, y1 = self.pattern_extent_mm()
        return np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], float)

    # ------------------------------------------------------------------ OpenCV
    def aruco_dictionary(self):
        import cv2

        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.aruco_dict))

    def charuco_board(self):
        """The matching ``cv2.aruco.CharucoBoard`` (OpenCV frame: origin at the outer corner)."""
        import cv2

        if self.kind != "charuco":
            raise InputError(f"{self.label()} is not a ChArUco board.")
        ids = np.arange(self.first_marker_id, self.first_marker_id + self.n_markers, dtype=np.int32)
        return cv2.aruco.CharucoBoard(self.squares, float(self.square_mm), float(self.marker_mm),
                                      self.aruco_dictionary(), ids)

    # ------------------------------------------------------------------ text
    def label(self) -> str:
        """One line that identifies the target, as printed on it."""
        if self.kind == "chessboard":
            return (f"chessboard {self.cols}x{self.rows} inner corners ({self.squares[0]}x{self.squares[1]} squares), "
                    f"square {self.square_mm:g} mm")
        if self.kind == "charuco":
            return (f"ChArUco {self.cols}x{self.rows} inner corners ({self.squares[0]}x{self.squares[1]} squares), "
                    f"square {self.square_mm:g} mm, marker {self.marker_mm:g} mm, {self.aruco_dict}"
                    + (f" from id {self.first_marker_id}" if self.first_marker_id else ""))
        word = "asymmetric circle grid" if self.kind == "acircles" else "circle grid"
        return (f"{word} {self.cols}x{self.rows} circles, spacing {self.spacing_mm:g} mm, "
                f"dot {self.dot_diameter_mm:g} mm")

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict:
        d = {"schema_version": SCHEMA_VERSION}
        d.update({k: v for k, v in asdict(self).items()})
        return d

    @classmethod
    def from_dict(cls, d: dict, source: str = "target definition") -> "TargetSpec":
        if not isinstance(d, dict):
            raise InputError(f"{source}: expected a JSON object with 'kind', 'cols', 'rows'.")
        return build_definition(cls, d, source, _CONVERTERS, required=("kind", "cols", "rows"),
                                version_label="target schema_version")

    def save(self, path: str | Path) -> Path:
        return save_definition(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> "TargetSpec":
        path = Path(path)
        spec = cls.from_dict(read_definition(path, "Target definition"), source=str(path))
        if not spec.name:
            spec = cls(**{**asdict(spec), "name": path.stem})
        return spec


#: definition-file field -> type, in the order they are checked
_CONVERTERS = {"cols": int, "rows": int, "square_mm": float, "spacing_mm": float, "marker_mm": float,
               "circle_diameter_mm": float, "margin_mm": float, "first_marker_id": int}


def _dict_size(name: str) -> int:
    if name == "DICT_ARUCO_ORIGINAL":
        return 1024
    return int(name.rsplit("_", 1)[1])


def standard_targets() -> dict[str, TargetSpec]:
    """The definitions shipped in ``calibration_targets/*.json`` (except other helpers' kinds)."""
    out: dict[str, TargetSpec] = {}
    for p in sorted(TARGETS_DIR.glob("*.json")):
        try:
            d = read_definition(p)
        except InputError:
            continue
        if isinstance(d, dict) and d.get("kind") in KINDS:
            out[p.stem] = TargetSpec.load(p)
    return out


def find_target(name_or_path: str) -> TargetSpec:
    """A standard target by name (file stem) or a definition file by path."""
    return find_definition(name_or_path, TargetSpec.load, standard_targets, "target definition")
