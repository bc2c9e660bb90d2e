"""Printable targets at exact scale: PDF (reportlab) and SVG, with a 100 mm scale bar and a label.

The page holds the pattern with its white margin, a label naming the spec (so the printout
says what it is) and its page size with the smallest ISO / US paper it fits, the board axes,
and a 100 mm scale bar with 10 mm ticks: measure it after printing; if it is not 100 mm the
printer scaled the page and the square size is wrong. ``page_advice(page_mm)`` gives the same
page facts (size, smallest papers, a warning when larger than A4) for the command line.

Geometry is built once as primitives in page millimetres (origin top-left, y down) and written
by either back end, so the PDF and the SVG are the same drawing.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from calibration_targets.spec import TargetSpec
from core.errors import InputError
from core.io.atomic import write_bytes_atomic, write_text_atomic

PAGES_MM = {"A4": (210.0, 297.0), "A3": (297.0, 420.0), "A2": (420.0, 594.0), "letter": (215.9, 279.4)}
PAGE_MARGIN_MM = 6.0     # unprintable border of ordinary printers
LABEL_MM = 16.0          # least room under the pattern for the label and the scale bar
SCALE_BAR_MM = 100.0
FONT = "Helvetica"       # PDF standard font; the SVG asks for Helvetica/Arial (same metrics)
LABEL_PT_MM, NOTE_PT_MM, BAR_TEXT_MM = 3.2, 2.2, 3.0   # font sizes (mm)
BAR_TEXT = "100 mm"
BAR_TEXT_GAP_MM = 2.0


# Standard cut-sheet papers, portrait (w, h) mm, smallest first within each family.
ISO_PAPERS_MM = (("A4", (210.0, 297.0)), ("A3", (297.0, 420.0)), ("A2", (420.0, 594.0)),
                 ("A1", (594.0, 841.0)), ("A0", (841.0, 1189.0)))
US_PAPERS_MM = (("Letter", (215.9, 279.4)), ("Legal", (215.9, 355.6)), ("Tabloid", (279.4, 431.8)),
                ("ANSI C", (431.8, 558.8)), ("ANSI D", (558.8, 863.6)))


@dataclass(frozen=True)
class PaperFit:
    """A standard paper a page fits on at 100 % scale: ``name`` ("A3"), ``orientation``
    ("portrait" or "landscape") and the paper's (w, h) mm in that orientation."""

    name: str
    orientation: str
    size_mm: tuple[float, float]

    def __str__(self) -> str:
        return f"{self.name} {self.orientation}"


def smallest_paper(page_mm: tuple[float, float], papers=ISO_PAPERS_MM) -> PaperFit | None:
    """The smallest paper of ``papers`` that holds a page of ``page_mm`` = (w, h) mm unscaled,
    in the orientation of the page (portrait when w <= h) if it fits that way; None when the
    page is larger than every paper of the list."""
    pw, ph = page_mm
    tol = 1e-6
    for name, (w, h) in papers:
        turns = (("portrait", (w, h)), ("landscape", (h, w)))
        if pw > ph:
            turns = turns[::-1]
        for orient, (a, b) in turns:
            if pw <= a + tol and ph <= b + tol:
                return PaperFit(name, orient, (a, b))
    return None


@dataclass(frozen=True)
class PageAdvice:
    """What a technician needs to print a page at 100 %: its size and the smallest ISO and
    US papers it fits on (None: larger than A0 / ANSI D)."""

    page_mm: tuple[float, float]
    iso: PaperFit | None
    us: PaperFit | None

    @property
    def fits_a4(self) -> bool:
        return self.iso is not None and self.iso.name == "A4"

    @property
    def fits_letter(self) -> bool:
        return self.us is not None and self.us.name == "Letter"

    @property
    def size_text(self) -> str:
        """"312.5 x 253.5 mm" (width x height)."""
        return f"{self.page_mm[0]:.1f} x {self.page_mm[1]:.1f} mm"

    def papers_text(self) -> str:
        """"A3 landscape or Tabloid landscape" (the smallest ISO and US papers it fits)."""
        names = [str(p) for p in (self.iso, self.us) if p is not None]
        if not names:
            return "no standard paper (larger than A0): use a plotter or a smaller target"
        return " or ".join(names)

    def note(self) -> str:
        """The page line printed on the target itself."""
        if self.iso is None and self.us is None:
            return f"page {self.size_text}, larger than A0"
        return f"page {self.size_text} (fits {self.papers_text()})"

    def summary(self) -> str:
        """The CLI line: the page size and the smallest papers it fits."""
        orient = "landscape" if self.page_mm[0] > self.page_mm[1] else "portrait"
        if self.iso is None and self.us is None:
            return f"page {self.size_text} ({orient}): larger than any standard paper (A0, ANSI D)."
        return f"page {self.size_text} ({orient}); smallest paper it fits: {self.papers_text()}."

    def warning(self) -> str | None:
        """A warning when the page is larger than A4, else None."""
        if self.fits_a4:
            return None
        where = f"Print it on {self.papers_text()}" if (self.iso or self.us) else "Use a plotter"
        return (f"the page ({self.size_text}) is larger than A4 (210 x 297 mm): printed at 100 % on A4 the board "
                f"is cut off, and 'fit to page' shrinks it to the wrong square size. {where} at 100 %, "
                "or choose a smaller board (--square-mm / --spacing-mm, fewer --cols/--rows).")


    def letter_note(self) -> str | None:
        """A note when the page fits A4 but not US Letter, else None."""
        if self.fits_a4 and not self.fits_letter:
            return (f"the {self.size_text} page fits A4 but not US Letter (215.9 x 279.4 mm): print it on A4 "
                    f"or {self.us or 'larger paper'}; on Letter its edges would be cut off.")
        return None


def page_advice(page_mm: tuple[float, float]) -> PageAdvice:
    """The page size and the smallest ISO and US papers it fits on (see PageAdvice)."""
    page_mm = (float(page_mm[0]), float(page_mm[1]))
    return PageAdvice(page_mm, smallest_paper(page_mm, ISO_PAPERS_MM), smallest_paper(page_mm, US_PAPERS_MM))


def text_width_mm(text: str, size_mm: float) -> float:
    """Width (mm) of ``text`` set in Helvetica at ``size_mm`` (reportlab's font metrics)."""
    from reportlab.pdfbase.pdfmetrics import stringWidth

    return float(stringWidth(text, FONT, size_mm))


def wrap_text(text: str, size_mm: float, width_mm: float) -> list[str]:
    """Split ``text`` at spaces into lines no wider than ``width_mm`` (a single longer word
    stays on its own line)."""
    lines: list[str] = []
    cur = ""
    for word in text.split():
        trial = f"{cur} {word}" if cur else word
        if cur and text_width_mm(trial, size_mm) > width_mm:
            lines.append(cur)
            cur = word
        else:
            cur = trial
    if cur:
        lines.append(cur)
    return lines or [""]


def scale_bar_block_mm() -> float:
    """Width (mm) of the scale bar with its "100 mm" label."""
    return SCALE_BAR_MM + BAR_TEXT_GAP_MM + text_width_mm(BAR_TEXT, BAR_TEXT_MM)


@dataclass
class Prim:
    """A drawing primitive in page mm (y down): rect (x, y, w, h), circle (cx, cy, r),
    line (x0, y0, x1, y1, width), text (x, y, size, string)."""

    kind: str
    a: tuple
    grey: float = 0.0   # 0 black .. 1 white


def _pattern_prims(spec: TargetSpec, ox: float, oy: float) -> list[Prim]:
    """Black parts of the pattern; (ox, oy) = page position of the board-frame origin."""
    prims: list[Prim] = []
    if spec.kind in ("chessboard", "charuco"):
        s = spec.square_mm
        sx, sy = spec.squares
        for j in range(sy):
            for i in range(sx):
                # Board-frame square index (i-1, j-1): black when the sum is even (top-left black).
                if ((i - 1) + (j - 1)) % 2 == 0:
                    prims.append(Prim("rect", (ox + (i - 1) * s, oy + (j - 1) * s, s, s)))
        if spec.kind == "charuco":
            prims += _marker_prims(spec, ox, oy)
    else:
        r = spec.dot_diameter_mm / 2
        for x, y, _ in spec.object_points():
            prims.append(Prim("circle", (ox + x, oy + y, r)))
    return prims


def _marker_prims(spec: TargetSpec, ox: float, oy: float) -> list[Prim]:
    board = spec.charuco_board()
    dictionary = spec.aruco_dictionary()
    cells = dictionary.markerSize + 2
    m = spec.marker_mm
    cell = m / cells
    s = spec.square_mm
    prims = []
    for mid, corners in zip(np.asarray(board.getIds()).ravel(), board.getObjPoints()):
        c = np.asarray(corners, float).reshape(4, 3)
        x0, y0 = c[:, 0].min() - s, c[:, 1].min() - s  # OpenCV frame -> ours (one square)
        bits = cv2.aruco.generateImageMarker(dictionary, int(mid), cells, borderBits=1)
        for r in range(cells):
            c0 = None
            for q in range(cells + 1):  # merge runs of black cells along the row
                black = q < cells and bits[r, q] < 128
                if black and c0 is None:
                    c0 = q
                elif not black and c0 is not None:
                    # A 0.02 mm bleed downwards hides the hairline seams viewers draw between
                    # abutting rows (markers only; the chessboard corners are not touched).
                    bleed = 0.02 if r < cells - 1 else 0.0
                    prims.append(Prim("rect", (ox + x0 + c0 * cell, oy + y0 + r * cell, (q - c0) * cell, cell + bleed)))
                    c0 = None
    return prims


def _label_lines(spec: TargetSpec, width_mm: float,
                 page_mm: tuple[float, float] | None = None) -> tuple[list[str], list[str]]:
    """Label and note lines wrapped to ``width_mm``; the note states the page size (and the
    smallest papers it fits) when ``page_mm`` is given."""
    page = (page_advice(page_mm).note() + "; ") if page_mm is not None else ""
    extra = (spec.description + " - " if spec.description else "") + page + \
        "print at 100 % (no 'fit to page'); the bar below must measure 100 mm"
    return wrap_text(spec.label(), LABEL_PT_MM, width_mm), wrap_text(extra, NOTE_PT_MM, width_mm)


def _label_height_mm(n_label: int, n_note: int) -> float:
    """Height of the label block under the sheet: label lines, note lines, the scale bar."""
    return max(LABEL_MM, 4.5 + 3.6 * (n_label - 1) + 3.6 + 2.8 * (n_note - 1) + 4.9 + 1.5)


def layout(spec: TargetSpec, page: str | tuple[float, float] = "auto") -> tuple[tuple[float, float], list[Prim]]:
    """Page size (w, h) mm and the primitives of the printable target.

    Everything (sheet, axes, label, note, scale bar and its "100 mm") lies inside the page
    less ``PAGE_MARGIN_MM``: ``auto`` makes the page just wide enough for the wider of the
    sheet and the scale bar with its label, and the text is wrapped to that width.
    """
    sx0, sy0, sx1, sy1 = spec.sheet_extent_mm()
    sheet_w, sheet_h = sx1 - sx0, sy1 - sy0
    pad = 0.25  # half the widest stroke: lines at the block's edge stay inside the margin
    content_w = max(sheet_w, scale_bar_block_mm())
    lab, note = _label_lines(spec, content_w)
    need_w = content_w + 2 * (PAGE_MARGIN_MM + pad)
    need_h = sheet_h + _label_height_mm(len(lab), len(note)) + 2 * (PAGE_MARGIN_MM + pad)
    if page == "auto":
        # The note states the page size, and its wrapping sets the page height: grow the page
        # until the note that names it fits (monotone, so this ends within a few passes).
        pw, ph = need_w, need_h
        for _ in range(20):
            lab, note = _label_lines(spec, content_w, (pw, ph))
            need_h = sheet_h + _label_height_mm(len(lab), len(note)) + 2 * (PAGE_MARGIN_MM + pad)
            if need_h <= ph + 1e-9:
                break
            ph = need_h
    else:
        if isinstance(page, str):
            if page not in PAGES_MM:
                raise InputError(f"Unknown page size '{page}'. Use auto, {', '.join(PAGES_MM)}.")
            pw, ph = PAGES_MM[page]
            name = page
        else:
            pw, ph = page
            name = f"{pw:g}x{ph:g} mm"
        if need_w > need_h and ph > pw:
            pw, ph = ph, pw  # landscape
        lab, note = _label_lines(spec, content_w, (pw, ph))
        need_h = sheet_h + _label_height_mm(len(lab), len(note)) + 2 * (PAGE_MARGIN_MM + pad)
        if need_w > pw or need_h > ph:
            fit = page_advice((need_w, need_h)).iso
            larger = f"--page {fit.name}" if fit is not None and fit.name in PAGES_MM else "a larger page"
            raise InputError(
                f"The target needs {need_w:.0f} x {need_h:.0f} mm (pattern, margin, label) but the {name} page is "
                f"{pw:.0f} x {ph:.0f} mm. Choose a larger page ({larger}), 'auto', or smaller squares/spacing.")
        # A larger page: the text may use its whole printable width.
        lab, note = _label_lines(spec, pw - 2 * (PAGE_MARGIN_MM + pad), (pw, ph))
        need_h = sheet_h + _label_height_mm(len(lab), len(note)) + 2 * (PAGE_MARGIN_MM + pad)
    text_w = max([text_width_mm(t, LABEL_PT_MM) for t in lab] + [text_width_mm(t, NOTE_PT_MM) for t in note])
    block_w = min(max(content_w, text_w), pw - 2 * (PAGE_MARGIN_MM + pad))
    ox = (pw - sheet_w) / 2 - sx0
    oy = PAGE_MARGIN_MM + pad + (ph - need_h) / 2 - sy0
    prims = _pattern_prims(spec, ox, oy)
    # Thin grey frame of the sheet (pattern + white margin), board axes, label and scale bar.
    x_sheet, y_sheet = ox + sx0, oy + sy0
    prims.append(Prim("frame", (x_sheet, y_sheet, sheet_w, sheet_h), 0.7))
    ax = min(spec.pitch_mm * 1.5, spec.quiet_mm * 2, 20.0)
    ay = oy + sy0 + spec.quiet_mm * 0.45
    head = min(2.0, ax / 4)
    prims.append(Prim("line", (ox, ay, ox + ax, ay, 0.3), 0.5))
    prims.append(Prim("line", (ox + ax - head, ay - head / 2, ox + ax, ay, 0.3), 0.5))
    prims.append(Prim("line", (ox + ax - head, ay + head / 2, ox + ax, ay, 0.3), 0.5))
    prims.append(Prim("text", (ox + ax + 1, ay + 1.0, 2.5, "x"), 0.5))
    axx = ox + sx0 + spec.quiet_mm * 0.45
    prims.append(Prim("line", (axx, oy, axx, oy + ax, 0.3), 0.5))
    prims.append(Prim("line", (axx - head / 2, oy + ax - head, axx, oy + ax, 0.3), 0.5))
    prims.append(Prim("line", (axx + head / 2, oy + ax - head, axx, oy + ax, 0.3), 0.5))
    prims.append(Prim("text", (axx - 1.0, oy + ax + 3, 2.5, "y"), 0.5))
    # The label block is centred under the sheet; the bar starts at its left edge.
    lx = (pw - block_w) / 2
    y = y_sheet + sheet_h + 4.5
    for k, line in enumerate(lab):
        if k:
            y += 3.6
        prims.append(Prim("text", (lx, y, LABEL_PT_MM, line)))
    y += 3.6
    for k, line in enumerate(note):
        if k:
            y += 2.8
        prims.append(Prim("text", (lx, y, NOTE_PT_MM, line), 0.25))
    by = y + 4.9
    prims.append(Prim("line", (lx, by, lx + SCALE_BAR_MM, by, 0.5)))
    for k in range(11):
        t = 3.0 if k % 5 == 0 else 1.8
        prims.append(Prim("line", (lx + 10 * k, by - t, lx + 10 * k, by, 0.3)))
    prims.append(Prim("text", (lx + SCALE_BAR_MM + BAR_TEXT_GAP_MM, by + 1, BAR_TEXT_MM, BAR_TEXT)))
    return (pw, ph), prims


def prim_extents_mm(prims: list[Prim]) -> tuple[float, float, float, float]:
    """(xmin, ymin, xmax, ymax) page mm of everything drawn (text by Helvetica metrics: from
    the baseline 0.75 x size up and 0.25 x size down; lines and frames with their stroke)."""
    xs0, ys0, xs1, ys1 = [], [], [], []
    for p in prims:
        if p.kind in ("rect", "frame"):
            x, y, w, h = p.a
            e = 0.1 if p.kind == "frame" else 0.0
            xs0.append(x - e), ys0.append(y - e), xs1.append(x + w + e), ys1.append(y + h + e)
        elif p.kind == "circle":
            cx, cy, r = p.a
            xs0.append(cx - r), ys0.append(cy - r), xs1.append(cx + r), ys1.append(cy + r)
        elif p.kind == "line":
            x0, y0, x1, y1, lw = p.a
            xs0.append(min(x0, x1) - lw / 2), ys0.append(min(y0, y1) - lw / 2)
            xs1.append(max(x0, x1) + lw / 2), ys1.append(max(y0, y1) + lw / 2)
        elif p.kind == "text":
            x, y, size, text = p.a
            xs0.append(x), ys0.append(y - 0.75 * size), xs1.append(x + text_width_mm(text, size)), ys1.append(y + 0.25 * size)
    return min(xs0), min(ys0), max(xs1), max(ys1)


# =========================================================================== back ends
def _svg(page: tuple[float, float], prims: list[Prim]) -> str:
    pw, ph = page

    def col(g: float) -> str:
        v = int(round(255 * g))
        return f"rgb({v},{v},{v})"

    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{pw:.3f}mm" height="{ph:.3f}mm" '
        f'viewBox="0 0 {pw:.4f} {ph:.4f}">',
        f'<rect x="0" y="0" width="{pw:.4f}" height="{ph:.4f}" fill="white"/>',
        '<g shape-rendering="crispEdges">',
    ]
    for p in prims:
        if p.kind == "rect":
            x, y, w, h = p.a
            out.append(f'<rect x="{x:.4f}" y="{y:.4f}" width="{w:.4f}" height="{h:.4f}" fill="{col(p.grey)}"/>')
    out.append("</g>")
    for p in prims:
        if p.kind == "circle":
            cx, cy, r = p.a
            out.append(f'<circle cx="{cx:.4f}" cy="{cy:.4f}" r="{r:.4f}" fill="{col(p.grey)}"/>')
        elif p.kind == "frame":
            x, y, w, h = p.a
            out.append(f'<rect x="{x:.4f}" y="{y:.4f}" width="{w:.4f}" height="{h:.4f}" fill="none" '
                       f'stroke="{col(p.grey)}" stroke-width="0.2"/>')
        elif p.kind == "line":
            x0, y0, x1, y1, lw = p.a
            out.append(f'<line x1="{x0:.4f}" y1="{y0:.4f}" x2="{x1:.4f}" y2="{y1:.4f}" stroke="{col(p.grey)}" '
                       f'stroke-width="{lw:.3f}"/>')
        elif p.kind == "text":
            x, y, size, text = p.a
            esc = text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
            out.append(f'<text x="{x:.4f}" y="{y:.4f}" font-family="Helvetica, Arial, sans-serif" '
                       f'font-size="{size:.2f}" fill="{col(p.grey)}">{esc}</text>')
    out.append("</svg>")
    return "\n".join(out) + "\n"


def _pdf(page: tuple[float, float], prims: list[Prim], title: str) -> bytes:
    import io

    from reportlab.lib.units import mm
    from reportlab.pdfgen import canvas

    pw, ph = page
    buf = io.BytesIO()
    c = canvas.Canvas(buf, pagesize=(pw * mm, ph * mm))
    c.setTitle(title)
    c.setAuthor("Weldscope")

    def Y(y: float) -> float:
        return (ph - y) * mm

    for p in prims:
        c.setFillGray(p.grey)
        c.setStrokeGray(p.grey)
        if p.kind == "rect":
            x, y, w, h = p.a
            c.rect(x * mm, Y(y + h), w * mm, h * mm, stroke=0, fill=1)
        elif p.kind == "circle":
            cx, cy, r = p.a
            c.circle(cx * mm, Y(cy), r * mm, stroke=0, fill=1)
        elif p.kind == "frame":
            x, y, w, h = p.a
            c.setLineWidth(0.2 * mm)
            c.rect(x * mm, Y(y + h), w * mm, h * mm, stroke=1, fill=0)
        elif p.kind == "line":
            x0, y0, x1, y1, lw = p.a
            c.setLineWidth(lw * mm)
            c.line(x0 * mm, Y(y0), x1 * mm, Y(y1))
        elif p.kind == "text":
            x, y, size, text = p.a
            c.setFont("Helvetica", size * mm)
            c.drawString(x * mm, Y(y), text)
    c.showPage()
    c.save()
    return buf.getvalue()


def page_size_mm(spec: TargetSpec, page: str | tuple[float, float] = "auto") -> tuple[float, float]:
    """(w, h) mm of the page ``render_target(spec, ..., page)`` writes."""
    return layout(spec, page)[0]


def render_target(spec: TargetSpec, out: str | Path, page: str | tuple[float, float] = "auto") -> Path:
    """Write the printable target to ``out`` (.pdf or .svg, chosen by the suffix), atomically."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".pdf", ".svg"):
        raise InputError(f"Output {out} must end in .pdf or .svg.")
    size, prims = layout(spec, page)
    if suffix == ".svg":
        return write_text_atomic(out, _svg(size, prims))
    return write_bytes_atomic(out, _pdf(size, prims, spec.label()))
