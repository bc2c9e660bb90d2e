"""The dot-matrix target of the preset stereo calibration (paper 002, section 3).

A square grid of black dots at ``pitch_mm`` (1 mm) with ONE red dot, the origin. Dot (a, b)
is ``a`` columns to the LEFT of the red dot and ``b`` rows ABOVE it, as seen by the cameras
(the paper's convention), so on the target at stage position y_m its world coordinates are
``[x, y, z] = [a * pitch, y_m, b * pitch]`` (see ``core.sim.stereo_rig`` for the world frame).

Target frame (used by the simulator's renderer): origin at the red dot, +x_t = world +x (to the
left as seen from the cameras), +y_t = world +z (up), z_t = 0 on the printed surface, +z_t
into the target (away from the cameras; world -y). So ``(x_t, y_t) = (a * pitch, b * pitch)``.

Definition files ``calibration_targets/dot_matrix_*.json`` (``"kind": "dot_matrix"``,
``"schema_version": 1``), fields as in ``DotMatrixTarget``. The printable generator writes
a PDF (reportlab) or SVG at exact scale, with a 100 mm scale bar to check the print.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from calibration_targets.definition_file import (SCHEMA_VERSION, build_definition, find_definition, read_definition,
                                               save_definition)
from calibration_targets.spec import TARGETS_DIR
from core.errors import InputError

KIND = "dot_matrix"
DEFAULT_NAME = "dot_matrix_1mm"


@dataclass(frozen=True)
class DotMatrixTarget:
    """A dot-matrix target.

    Attributes:
        pitch_mm: centre distance of neighbouring dots along rows and columns (mm).
        dot_diameter_mm: printed diameter of every dot, the red one included (mm).
        a_min, a_max: column indices printed (a > 0 is left of the red dot, seen from the cameras).
        b_min, b_max: row indices printed (b > 0 is above the red dot).
        paper_bgr, dot_bgr, origin_bgr: diffuse reflectances (0..1, B, G, R order) used by the
            simulator and as the print colours (the red dot prints as pure red).
        margin_mm: white quiet zone around the dots (mm).
        name: short identifier (the definition file's stem for the standard ones).
        description: free text printed on the target label.
    """

    pitch_mm: float = 1.0
    dot_diameter_mm: float = 0.4
    a_min: int = -18
    a_max: int = 18
    b_min: int = -24
    b_max: int = 24
    paper_bgr: tuple[float, float, float] = (0.84, 0.86, 0.88)
    dot_bgr: tuple[float, float, float] = (0.05, 0.05, 0.05)
    origin_bgr: tuple[float, float, float] = (0.10, 0.08, 0.80)
    margin_mm: float = 3.0
    name: str = DEFAULT_NAME
    description: str = "Preset stereo calibration target, 1 mm dot matrix with red origin"

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise InputError with a plain message when the definition is not usable."""
        if not self.pitch_mm > 0:
            raise InputError(f"Dot-matrix target '{self.name}': pitch_mm must be > 0 (got {self.pitch_mm}).")
        if not 0 < self.dot_diameter_mm < self.pitch_mm:
            raise InputError(
                f"Dot-matrix target '{self.name}': dot_diameter_mm {self.dot_diameter_mm} must be between 0 "
                f"and the pitch {self.pitch_mm} mm (the dots would touch). 0.4 x pitch is a good choice."
            )
        if not (self.a_min < 0 < self.a_max and self.b_min < 0 < self.b_max):
            raise InputError(
                f"Dot-matrix target '{self.name}': the red origin (0, 0) must be inside the grid with dots on "
                f"every side; got a {self.a_min}..{self.a_max}, b {self.b_min}..{self.b_max}."
            )

    # ------------------------------------------------------------------ geometry
    @property
    def shape(self) -> tuple[int, int]:
        """(columns, rows) of dots."""
        return (self.a_max - self.a_min + 1, self.b_max - self.b_min + 1)

    @property
    def n_dots(self) -> int:
        c, r = self.shape
        return c * r

    def indices(self) -> np.ndarray:
        """(M, 2) int (a, b) of every dot, b-major (a fastest)."""
        a, b = np.meshgrid(np.arange(self.a_min, self.a_max + 1), np.arange(self.b_min, self.b_max + 1))
        return np.column_stack([a.ravel(), b.ravel()]).astype(int)

    def dot_positions_mm(self) -> np.ndarray:
        """(M, 2) target-frame centres (x_t, y_t) = (a, b) * pitch (mm), same order as ``indices``."""
        return self.indices().astype(float) * self.pitch_mm

    def world_points(self, y_mm: float, indices: np.ndarray | None = None) -> np.ndarray:
        """World coordinates [a * pitch, y_mm, b * pitch] (mm) of dots (default: all) at stage y."""
        ab = self.indices() if indices is None else np.asarray(indices).reshape(-1, 2)
        ab = ab.astype(float)
        return np.column_stack([ab[:, 0] * self.pitch_mm, np.full(len(ab), float(y_mm)), ab[:, 1] * self.pitch_mm])

    def extent_mm(self) -> tuple[float, float, float, float]:
        """Dotted area (x_min, y_min, x_max, y_max) in the target frame, dot edges included (mm)."""
        r = self.dot_diameter_mm / 2
        p = self.pitch_mm
        return (self.a_min * p - r, self.b_min * p - r, self.a_max * p + r, self.b_max * p + r)

    def albedo_bgr(self, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
        """Reflectance (..., 3) BGR at target-frame points (mm); paper outside the dots.

        Points beyond the dotted area plus the margin return NaN (off the target sheet).
        """
        x = np.asarray(x_mm, np.float32)
        y = np.asarray(y_mm, np.float32)
        p = np.float32(self.pitch_mm)
        a = np.rint(x / p)
        b = np.rint(y / p)
        inside = (a >= self.a_min) & (a <= self.a_max) & (b >= self.b_min) & (b <= self.b_max)
        r2 = (x - a * p) ** 2 + (y - b * p) ** 2
        dot = inside & (r2 <= np.float32((self.dot_diameter_mm / 2) ** 2))
        origin = dot & (a == 0) & (b == 0)
        out = np.empty(x.shape + (3,), np.float32)
        out[...] = np.asarray(self.paper_bgr, np.float32)
        out[dot] = np.asarray(self.dot_bgr, np.float32)
        out[origin] = np.asarray(self.origin_bgr, np.float32)
        x0, y0, x1, y1 = self.extent_mm()
        m = self.margin_mm
        off = (x < x0 - m) | (x > x1 + m) | (y < y0 - m) | (y > y1 + m)
        out[off] = np.nan
        return out

    def label(self) -> str:
        c, r = self.shape
        return (f"dot matrix {c}x{r} dots, pitch {self.pitch_mm:g} mm, dot {self.dot_diameter_mm:g} mm, "
                f"a {self.a_min}..{self.a_max}, b {self.b_min}..{self.b_max}, red origin at (0, 0)")

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict:
        d = {"schema_version": SCHEMA_VERSION, "kind": KIND}
        d.update(asdict(self))
        return d

    @classmethod
    def from_dict(cls, d: dict, source: str = "dot-matrix target definition") -> "DotMatrixTarget":
        if not isinstance(d, dict) or d.get("kind", KIND) != KIND:
            raise InputError(f"{source}: not a dot-matrix target definition (expected \"kind\": \"{KIND}\").")
        return build_definition(cls, d, source, _CONVERTERS, also_allowed=("schema_version", "kind"))

    def save(self, path: str | Path) -> Path:
        return save_definition(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> "DotMatrixTarget":
        path = Path(path)
        return cls.from_dict(read_definition(path, "Dot-matrix target definition"), source=str(path))


def _colour(v) -> tuple[float, ...]:
    return tuple(float(c) for c in v)


#: definition-file field -> type, in the order they are checked
_CONVERTERS = {"pitch_mm": float, "dot_diameter_mm": float, "margin_mm": float, "a_min": int, "a_max": int,
               "b_min": int, "b_max": int, "paper_bgr": _colour, "dot_bgr": _colour, "origin_bgr": _colour}


def standard_dot_targets() -> dict[str, DotMatrixTarget]:
    """The dot-matrix definitions shipped as ``calibration_targets/dot_matrix_*.json``."""
    out = {}
    for p in sorted(TARGETS_DIR.glob("dot_matrix_*.json")):
        out[p.stem] = DotMatrixTarget.load(p)
    return out


def default_target() -> DotMatrixTarget:
    """The standard 1 mm target (``dot_matrix_1mm.json`` when present, else the built-in)."""
    p = TARGETS_DIR / f"{DEFAULT_NAME}.json"
    return DotMatrixTarget.load(p) if p.exists() else DotMatrixTarget()


def find_dot_target(name_or_path: str | None) -> DotMatrixTarget:
    """A dot-matrix target by standard name, by .json path, or the default for None."""
    if not name_or_path:
        return default_target()
    return find_definition(name_or_path, DotMatrixTarget.load, standard_dot_targets, "dot-matrix target")


# ====================================================================== printing
A4_MM = (210.0, 297.0)
SCALE_BAR_MM = 100.0


def _layout(t: DotMatrixTarget, page_mm: tuple[float, float]) -> dict:
    """Page positions (mm, origin bottom-left, y up) of the grid origin and the scale bar."""
    w, h = page_mm
    x0, y0, x1, y1 = t.extent_mm()
    gw, gh = (x1 - x0) + 2 * t.margin_mm, (y1 - y0) + 2 * t.margin_mm
    if gw + 20 > w or gh + 70 > h:
        raise InputError(
            f"The target {t.label()} ({gw:.0f} x {gh:.0f} mm) does not fit on a {w:.0f} x {h:.0f} mm page "
            "with its scale bar; use a larger page or fewer dots."
        )
    # Seen from the cameras, +a is to the LEFT: page x = cx - a * pitch; +b is up: y = cy + b * pitch.
    cx = w / 2 + (x0 + x1) / 2  # centres the dotted area horizontally (+a goes left)
    cy = h - 25.0 - t.margin_mm - y1
    return {"cx": cx, "cy": cy, "bar_x": (w - SCALE_BAR_MM) / 2, "bar_y": 30.0}


def _dots_page(t: DotMatrixTarget, lay: dict) -> tuple[np.ndarray, np.ndarray]:
    ab = t.indices()
    px = lay["cx"] - ab[:, 0] * t.pitch_mm
    py = lay["cy"] + ab[:, 1] * t.pitch_mm
    return np.column_stack([px, py]), (ab[:, 0] == 0) & (ab[:, 1] == 0)


def _text_lines(t: DotMatrixTarget) -> list[str]:
    return [
        f"Weldscope {t.name}: {t.label()}",
        "PRINT AT 100 % (no 'fit to page'), then check the 100 mm bar with a ruler (99.9-100.1 mm).",
        "Mount flat, printed side facing the cameras, this text at the bottom.",
        "Seen from the cameras: +a (world +x) to the LEFT of the red dot, +b (world +z) UP.",
    ]


def write_pdf(target: DotMatrixTarget, path: str | Path, page_mm: tuple[float, float] = A4_MM) -> Path:
    """Write a printable PDF of ``target`` at exact scale (1 PDF unit = 1/72 in, mm converted).

    The page holds the dots (black, one pure red origin), a 100 mm scale bar with 10 mm ticks
    and the printing instructions. Written atomically.
    """
    import io

    from reportlab.lib.units import mm
    from reportlab.pdfgen import canvas

    from core.io.atomic import write_bytes_atomic

    lay = _layout(target, page_mm)
    buf = io.BytesIO()
    c = canvas.Canvas(buf, pagesize=(page_mm[0] * mm, page_mm[1] * mm))
    c.setTitle(f"Weldscope {target.name}")
    c.setAuthor("Weldscope")
    c.setSubject(target.label())
    xy, is_origin = _dots_page(target, lay)
    r = target.dot_diameter_mm / 2 * mm
    c.setStrokeColorRGB(0, 0, 0)
    c.setFillColorRGB(0, 0, 0)
    for (x, y), o in zip(xy, is_origin):
        if o:
            continue
        c.circle(x * mm, y * mm, r, stroke=0, fill=1)
    xo, yo = xy[is_origin][0]
    c.setFillColorRGB(1, 0, 0)
    c.circle(xo * mm, yo * mm, r, stroke=0, fill=1)
    # axis arrows outside the dotted area (left edge)
    c.setFillColorRGB(0, 0, 0)
    c.setLineWidth(0.3 * mm)
    x0, y0, x1, y1 = target.extent_mm()
    ax_y = lay["cy"] + y0 - target.margin_mm - 4
    c.line((lay["cx"] - 0) * mm, ax_y * mm, (lay["cx"] - 10) * mm, ax_y * mm)
    c.line((lay["cx"] - 10) * mm, ax_y * mm, (lay["cx"] - 8.5) * mm, (ax_y + 0.8) * mm)
    c.line((lay["cx"] - 10) * mm, ax_y * mm, (lay["cx"] - 8.5) * mm, (ax_y - 0.8) * mm)
    c.setFont("Helvetica", 7)
    c.drawString((lay["cx"] - 16) * mm, (ax_y - 1) * mm, "+x (a)")
    # scale bar
    bx, by = lay["bar_x"], lay["bar_y"]
    c.setLineWidth(0.25 * mm)
    c.line(bx * mm, by * mm, (bx + SCALE_BAR_MM) * mm, by * mm)
    for k in range(11):
        tick = 4.0 if k % 5 == 0 else 2.5
        c.line((bx + 10 * k) * mm, by * mm, (bx + 10 * k) * mm, (by + tick) * mm)
        c.drawCentredString((bx + 10 * k) * mm, (by + 5) * mm, f"{10 * k}")
    c.drawString(bx * mm, (by - 5) * mm, "100 mm scale bar (tick to tick: 10 mm)")
    c.setFont("Helvetica", 8)
    for i, line in enumerate(_text_lines(target)):
        c.drawString(15 * mm, (by - 12 - 4.5 * i) * mm, line)
    c.showPage()
    c.save()
    return write_bytes_atomic(path, buf.getvalue())


def svg_text(target: DotMatrixTarget, page_mm: tuple[float, float] = A4_MM) -> str:
    """The target as an SVG document in mm (width/height in mm, viewBox in mm, y down)."""
    w, h = page_mm
    lay = _layout(target, page_mm)
    xy, is_origin = _dots_page(target, lay)
    r = target.dot_diameter_mm / 2
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w:g}mm" height="{h:g}mm" viewBox="0 0 {w:g} {h:g}">',
        f"<title>Weldscope {target.name}: {target.label()}</title>",
        '<rect x="0" y="0" width="100%" height="100%" fill="#ffffff"/>',
        '<g fill="#000000">',
    ]
    for (x, y), o in zip(xy, is_origin):
        if not o:
            out.append(f'<circle cx="{x:.4f}" cy="{h - y:.4f}" r="{r:.4f}"/>')
    out.append("</g>")
    xo, yo = xy[is_origin][0]
    out.append(f'<circle cx="{xo:.4f}" cy="{h - yo:.4f}" r="{r:.4f}" fill="#ff0000"/>')
    bx, by = lay["bar_x"], h - lay["bar_y"]
    out.append(f'<g stroke="#000000" stroke-width="0.25" fill="none"><line x1="{bx:g}" y1="{by:g}" x2="{bx + SCALE_BAR_MM:g}" y2="{by:g}"/>')
    for k in range(11):
        tick = 4.0 if k % 5 == 0 else 2.5
        out.append(f'<line x1="{bx + 10 * k:g}" y1="{by:g}" x2="{bx + 10 * k:g}" y2="{by - tick:g}"/>')
    out.append("</g>")
    out.append('<g font-family="Helvetica, Arial, sans-serif" font-size="2.8" fill="#000000">')
    out.append(f'<text x="{bx:g}" y="{by + 5:g}">100 mm scale bar (tick to tick: 10 mm)</text>')
    for i, line in enumerate(_text_lines(target)):
        esc = line.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
        out.append(f'<text x="15" y="{by + 12 + 4.5 * i:g}">{esc}</text>')
    out.append("</g></svg>")
    return "\n".join(out) + "\n"


def write_svg(target: DotMatrixTarget, path: str | Path, page_mm: tuple[float, float] = A4_MM) -> Path:
    """Write the target as an SVG at exact scale (mm units). Written atomically."""
    from core.io.atomic import write_text_atomic

    return write_text_atomic(path, svg_text(target, page_mm))


def write_printable(target: DotMatrixTarget, path: str | Path) -> Path:
    """PDF or SVG by the file suffix."""
    p = Path(path)
    if p.suffix.lower() == ".svg":
        return write_svg(target, p)
    if p.suffix.lower() == ".pdf":
        return write_pdf(target, p)
    raise InputError(f"{p}: choose a .pdf or .svg file name for the printable target.")
