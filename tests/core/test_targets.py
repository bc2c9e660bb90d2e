"""Target definitions, printable output at exact scale, and the simulated albedo layout."""
from __future__ import annotations

import re

import cv2
import numpy as np
import pytest

from calibration_targets.render import layout, render_target
from calibration_targets.spec import TargetSpec, find_target, standard_targets
from core.errors import InputError
from core.sim.board import target_albedo


def test_object_points_chessboard_frame():
    s = TargetSpec("chessboard", 9, 6, square_mm=25.0)
    p = s.object_points()
    assert p.shape == (54, 3)
    assert np.allclose(p[0], [0, 0, 0]) and np.allclose(p[1], [25, 0, 0])      # x along cols
    assert np.allclose(p[9], [0, 25, 0])                                        # y along rows
    assert np.allclose(p[-1], [200, 125, 0]) and np.all(p[:, 2] == 0)
    assert s.squares == (10, 7)
    assert s.pattern_extent_mm() == (-25, -25, 225, 150)


def test_object_points_acircles_layout():
    s = TargetSpec("acircles", 4, 11, spacing_mm=20.0)
    p = s.object_points()
    assert p.shape == (44, 3)
    assert np.allclose(p[:4, 0], [0, 40, 80, 120])          # in-row pitch = 2 x spacing
    assert np.allclose(p[4:8, 0], [20, 60, 100, 140])       # odd rows shifted by one spacing
    assert np.allclose(p[4:8, 1], 20)
    # nearest neighbours are diagonal at sqrt(2) x spacing
    d = np.linalg.norm(p[:, None, :2] - p[None, :, :2], axis=2) + np.eye(44) * 1e9
    assert d.min() == pytest.approx(20 * np.sqrt(2))


@pytest.mark.parametrize("kw, words", [
    (dict(kind="chessboard", cols=1, rows=6, square_mm=10), "inner corners"),
    (dict(kind="chessboard", cols=9, rows=6), "square_mm"),
    (dict(kind="charuco", cols=9, rows=6, square_mm=10, marker_mm=12), "smaller than its square"),
    (dict(kind="charuco", cols=30, rows=30, square_mm=10, marker_mm=7, aruco_dict="DICT_4X4_50"), "markers"),
    (dict(kind="circles", cols=4, rows=4, spacing_mm=10, circle_diameter_mm=11), "touch"),
    (dict(kind="hexagons", cols=4, rows=4), "Unknown target kind"),
])
def test_invalid_specs_explain(kw, words):
    with pytest.raises(InputError, match=words):
        TargetSpec(**kw)


def test_json_round_trip_and_standard_definitions(tmp_path):
    s = TargetSpec("charuco", 9, 6, square_mm=25, marker_mm=18, aruco_dict="DICT_5X5_100", name="x")
    p = s.save(tmp_path / "t.json")
    assert TargetSpec.load(p) == s
    std = standard_targets()
    assert {"chessboard_9x6_20mm", "charuco_9x6_20mm", "acircles_4x11_20mm", "chessboard_6x8_40mm"} <= set(std)
    assert std["chessboard_6x8_40mm"].pattern_size == (6, 8)
    (tmp_path / "bad.json").write_text('{"kind": "chessboard", "cols": 9, "rows": 6, "square_mm": 10, "colour": 1}')
    with pytest.raises(InputError, match="colour"):
        TargetSpec.load(tmp_path / "bad.json")
    with pytest.raises(InputError, match="No target definition"):
        find_target("no_such_board")


def _svg_rects(svg: str):
    return [tuple(float(v) for v in m) for m in
            re.findall(r'<rect x="([\d.]+)" y="([\d.]+)" width="([\d.]+)" height="([\d.]+)" fill="rgb\(0,0,0\)"', svg)]


def test_svg_exact_scale_and_scale_bar(tmp_path):
    s = TargetSpec("chessboard", 9, 6, square_mm=20.0)
    out = render_target(s, tmp_path / "b.svg", page="A4")
    svg = out.read_text()
    assert 'width="297.000mm" height="210.000mm"' in svg          # A4 landscape, 1 user unit = 1 mm
    rects = _svg_rects(svg)
    assert len(rects) == 35                                       # half of the 10 x 7 squares are black
    assert all(r[2] == pytest.approx(20.0) and r[3] == pytest.approx(20.0) for r in rects)
    # the top-left square is black: the smallest x and y rect is at the pattern's corner
    xs, ys = min(r[0] for r in rects), min(r[1] for r in rects)
    assert (xs, ys) in [(r[0], r[1]) for r in rects]
    # 100 mm scale bar with 11 ticks
    bar = re.findall(r'<line x1="([\d.]+)" y1="([\d.]+)" x2="([\d.]+)" y2="([\d.]+)" stroke="rgb\(0,0,0\)" stroke-width="0.500"', svg)
    assert len(bar) == 1 and float(bar[0][2]) - float(bar[0][0]) == pytest.approx(100.0)
    assert "100 mm" in svg and "9x6 inner corners" in svg


def test_pdf_page_size_and_too_small_page(tmp_path):
    s = find_target("chessboard_9x6_20mm")
    out = render_target(s, tmp_path / "b.pdf", page="A4")
    data = out.read_bytes()
    assert data.startswith(b"%PDF")
    box = re.search(rb"/MediaBox \[\s*0 0 ([\d.]+) ([\d.]+)\s*\]", data)
    assert box and float(box.group(1)) == pytest.approx(297 * 72 / 25.4, abs=0.1)
    with pytest.raises(InputError, match="larger page"):
        layout(TargetSpec("chessboard", 9, 6, square_mm=40.0), "A4")
    with pytest.raises(InputError, match=r"\.pdf or \.svg"):
        render_target(s, tmp_path / "b.png")


def test_charuco_svg_markers_are_decodable(tmp_path):
    """Rasterise the SVG geometry and let OpenCV's own detector read the board (independent of our sim)."""
    s = TargetSpec("charuco", 5, 4, square_mm=20.0, marker_mm=14.0, aruco_dict="DICT_4X4_50")
    (pw, ph), prims = layout(s, "auto")
    ppm = 8  # px per mm
    img = np.full((int(ph * ppm), int(pw * ppm)), 255, np.uint8)
    for p in prims:
        if p.kind == "rect" and p.grey == 0:
            x, y, w, h = (np.array(p.a) * ppm)
            img[int(round(y)):int(round(y + h)), int(round(x)):int(round(x + w))] = 0
    det = cv2.aruco.CharucoDetector(s.charuco_board())
    corners, ids, _, mids = det.detectBoard(img)
    assert mids is not None and len(mids) == s.n_markers
    assert ids is not None and len(ids) == s.n_points


def test_albedo_layout():
    s = TargetSpec("chessboard", 9, 6, square_mm=10.0)
    a = target_albedo(s)
    x = np.array([-5.0, 5.0, -15.0, 500.0, 85.0], np.float32)
    y = np.array([-5.0, -5.0, -5.0, 0.0, 55.0], np.float32)
    v = a(x, y)
    assert v[0] < 0.2 and v[1] > 0.8            # top-left square black, its neighbour white
    assert v[2] > 0.8                           # white margin
    assert np.isnan(v[3])                       # off the sheet: background
    assert v[4] > 0.8                           # bottom-right square (8, 5) of 10 x 7: white
    # Box-filtered edge: a footprint straddling the edge x = 0 by 30 % gives 30 % white.
    f = a(np.array([-0.2], np.float32), np.array([-5.0], np.float32), np.float32(1.0), np.float32(0.01))
    assert f[0] == pytest.approx(0.05 + 0.3 * (0.90 - 0.05), abs=1e-4)


def test_cli_prints_the_dot_matrix_target(tmp_path):
    from app.cli import main

    out = tmp_path / "dots.svg"
    assert main(["target", "dot_matrix_1mm", "--out", str(out)]) == 0
    svg = out.read_text()
    assert svg.count("<circle") >= 37 * 49 and "100 mm" in svg


# ----------------------------------------------------------------- everything on the page
def _svg_drawn_extents(svg: str):
    """(xmin, ymin, xmax, ymax) mm of every drawn element of our SVG (text by Helvetica metrics)."""
    from calibration_targets.render import text_width_mm

    xs0, ys0, xs1, ys1 = [], [], [], []
    for m in re.finditer(r'<rect x="([\d.-]+)" y="([\d.-]+)" width="([\d.]+)" height="([\d.]+)"', svg):
        x, y, w, h = map(float, m.groups())
        if (x, y) == (0.0, 0.0):
            continue  # the white page background
        xs0.append(x), ys0.append(y), xs1.append(x + w), ys1.append(y + h)
    for m in re.finditer(r'<circle cx="([\d.-]+)" cy="([\d.-]+)" r="([\d.]+)"', svg):
        cx, cy, r = map(float, m.groups())
        xs0.append(cx - r), ys0.append(cy - r), xs1.append(cx + r), ys1.append(cy + r)
    for m in re.finditer(r'<line x1="([\d.-]+)" y1="([\d.-]+)" x2="([\d.-]+)" y2="([\d.-]+)" [^>]*stroke-width="([\d.]+)"', svg):
        x0, y0, x1, y1, lw = map(float, m.groups())
        xs0.append(min(x0, x1) - lw / 2), ys0.append(min(y0, y1) - lw / 2)
        xs1.append(max(x0, x1) + lw / 2), ys1.append(max(y0, y1) + lw / 2)
    texts = []
    for m in re.finditer(r'<text x="([\d.-]+)" y="([\d.-]+)" [^>]*font-size="([\d.]+)"[^>]*>(.*?)</text>', svg):
        x, y, size = map(float, m.groups()[:3])
        text = m.group(4).replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&")
        texts.append(text)
        xs0.append(x), ys0.append(y - 0.75 * size), xs1.append(x + text_width_mm(text, size)), ys1.append(y + 0.25 * size)
    return (min(xs0), min(ys0), max(xs1), max(ys1)), texts


def _pdf_drawn_extents(data: bytes):
    """(page w, page h) pt and (xmin, ymin, xmax, ymax) pt of every path point and text box
    of a reportlab PDF (content stream decoded independently of the renderer)."""
    import base64
    import zlib

    from reportlab.pdfbase.pdfmetrics import stringWidth

    box = re.search(rb"/MediaBox \[\s*0 0 ([\d.]+) ([\d.]+)\s*\]", data)
    raw = re.search(rb"stream\r?\n(.*?)endstream", data, re.S).group(1).strip()
    content = zlib.decompress(base64.a85decode(raw, adobe=True)).decode("latin-1")
    xs, ys = [], []
    for m in re.finditer(r"((?:-?[\d.]+\s+)+)(m|l|c|re)\b", content):
        v = [float(t) for t in m.group(1).split()]
        if m.group(2) == "re":
            x, y, w, h = v[-4:]
            xs += [x, x + w]
            ys += [y, y + h]
        else:
            n = {"m": 2, "l": 2, "c": 6}[m.group(2)]
            xs += v[-n::2]
            ys += v[-n + 1::2]
    size = 12.0
    for m in re.finditer(r"/F1 ([\d.]+) Tf|1 0 0 1 ([\d.-]+) ([\d.-]+) Tm \(((?:[^()\\]|\\.)*)\) Tj", content):
        if m.group(1):
            size = float(m.group(1))
            continue
        x, y = float(m.group(2)), float(m.group(3))
        text = re.sub(r"\\(.)", r"\1", m.group(4))
        xs += [x, x + stringWidth(text, "Helvetica", size)]
        ys += [y - 0.25 * size, y + 0.75 * size]
    return (float(box.group(1)), float(box.group(2))), (min(xs), min(ys), max(xs), max(ys))


@pytest.mark.parametrize("name", sorted(standard_targets()))
def test_bar_label_and_text_lie_inside_the_page(tmp_path, name):
    """QA issue 3: on small targets the 100 mm bar, its label and the text ran off the auto page."""
    from calibration_targets.render import PAGE_MARGIN_MM

    spec = standard_targets()[name]
    pages = ["auto", "A4"]
    for page in pages:
        try:
            out = render_target(spec, tmp_path / f"t_{page}.svg", page=page)
        except InputError as exc:
            assert page == "A4" and "larger page" in str(exc)   # too big for A4: refused, not cut
            continue
        svg = out.read_text()
        pw, ph = map(float, re.search(r'viewBox="0 0 ([\d.]+) ([\d.]+)"', svg).groups())
        (x0, y0, x1, y1), texts = _svg_drawn_extents(svg)
        tol = 1e-3
        assert x0 >= PAGE_MARGIN_MM - tol and y0 >= PAGE_MARGIN_MM - tol, (page, x0, y0)
        assert x1 <= pw - PAGE_MARGIN_MM + tol and y1 <= ph - PAGE_MARGIN_MM + tol, (page, pw, ph, x1, y1)
        # the bar is exactly 100 mm, with its "100 mm" label right of it, both on the page
        bar = re.findall(r'<line x1="([\d.]+)" y1="([\d.]+)" x2="([\d.]+)" y2="([\d.]+)" stroke="rgb\(0,0,0\)" '
                         r'stroke-width="0.500"', svg)
        assert len(bar) == 1 and float(bar[0][2]) - float(bar[0][0]) == pytest.approx(100.0)
        assert "100 mm" in texts and float(bar[0][2]) < pw - PAGE_MARGIN_MM
        # the whole label and note are printed (wrapping may split them into lines)
        words = " ".join(texts).split()
        assert " ".join(spec.label().split()) in " ".join(words)
        if spec.description:
            assert " ".join(spec.description.split()) in " ".join(words)
        if page == "auto":  # "just large enough": no more than the margins around the content
            assert x0 < PAGE_MARGIN_MM + 0.5 and x1 > pw - PAGE_MARGIN_MM - 0.5
        # PDF: same page and everything drawn inside its MediaBox (less the margin)
        pdf = render_target(spec, tmp_path / f"t_{page}.pdf", page=page).read_bytes()
        (bw, bh), (px0, py0, px1, py1) = _pdf_drawn_extents(pdf)
        mm = 72 / 25.4
        assert bw == pytest.approx(pw * mm, abs=0.01) and bh == pytest.approx(ph * mm, abs=0.01)
        m = PAGE_MARGIN_MM * mm - 0.01
        assert px0 >= m and py0 >= m and px1 <= bw - m and py1 <= bh - m, (page, (px0, py0, px1, py1), (bw, bh))


# ----------------------------------------------------------------- page size and paper (QA issue 3, defect 7)
@pytest.mark.parametrize("page, iso, us", [
    ((312.5, 253.5), "A3 landscape", "Tabloid landscape"),     # 9x6 board, 25 mm squares
    ((242.5, 198.5), "A4 landscape", "Letter landscape"),
    ((190.0, 250.0), "A4 portrait", "Letter portrait"),
    ((210.0, 297.0), "A4 portrait", "Legal portrait"),         # exactly A4: not Letter (279.4 mm tall)
    ((837.5, 603.5), "A0 landscape", None),                    # larger than ANSI D (863.6 x 558.8)
    ((1200.0, 900.0), None, None),
])
def test_smallest_paper(page, iso, us):
    from calibration_targets.render import page_advice

    a = page_advice(page)
    assert (str(a.iso) if a.iso else None) == iso and (str(a.us) if a.us else None) == us
    assert a.fits_a4 == (iso is not None and iso.startswith("A4 "))
    assert (a.warning() is None) == a.fits_a4
    if not a.fits_a4:
        assert "larger than A4" in a.warning() and f"{page[0]:.1f} x {page[1]:.1f} mm" in a.warning()


def _svg_texts(svg: str) -> str:
    return " ".join(re.findall(r"<text [^>]*>(.*?)</text>", svg))


def test_cli_states_page_size_and_warns_above_a4(tmp_path, capsys):
    """A 9x6 board of 25 mm squares: 10 x 7 squares + one square of margin each side + 6.25 mm
    border = 312.5 mm wide, larger than A4: the summary and the print say so."""
    from app.cli import main

    out = tmp_path / "cb.svg"
    assert main(["target", "chessboard", "--cols", "9", "--rows", "6", "--square-mm", "25", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    svg = out.read_text()
    pw, ph = map(float, re.search(r'viewBox="0 0 ([\d.]+) ([\d.]+)"', svg).groups())
    assert pw == pytest.approx(12 * 25 + 2 * 6.25)
    size = f"{pw:.1f} x {ph:.1f} mm"
    assert f"page {size} (landscape)" in text
    assert "A3 landscape" in text and "Tabloid landscape" in text
    assert "WARNING" in text and "larger than A4" in text
    assert "100 %" in text and "fit to page" in text
    printed = " ".join(_svg_texts(svg).split())
    assert f"page {size} (fits A3 landscape or Tabloid landscape)" in printed
    assert "print at 100 % (no 'fit to page')" in printed

    # an A4-sized board: the page and its paper, no warning; --json carries the same facts
    out2 = tmp_path / "small.pdf"
    assert main(["target", "chessboard_9x6_20mm", "--out", str(out2)]) == 0
    text = capsys.readouterr().out
    assert "A4 landscape" in text and "WARNING" not in text
    assert main(["target", "chessboard", "--cols", "9", "--rows", "6", "--square-mm", "25", "--out", str(out),
                 "--json"]) == 0
    import json
    doc = json.loads(capsys.readouterr().out)
    assert doc["page_mm"] == [pytest.approx(pw), pytest.approx(ph)] and not doc["fits_a4"]
    assert doc["smallest_paper"]["iso"]["name"] == "A3" and "larger than A4" in doc["warning"]


@pytest.mark.parametrize("name", sorted(standard_targets()))
def test_printed_page_size_matches_the_page(tmp_path, name):
    """The page size printed on every standard target is the size of the page it is on."""
    spec = standard_targets()[name]
    for page in ("auto", "A3"):
        try:
            svg = render_target(spec, tmp_path / f"p_{page}.svg", page=page).read_text()
        except InputError as exc:
            assert page == "A3" and "larger page (--page A2)" in str(exc)   # too big for A3: refused, not cut
            continue
        pw, ph = map(float, re.search(r'viewBox="0 0 ([\d.]+) ([\d.]+)"', svg).groups())
        printed = " ".join(_svg_texts(svg).split())
        assert f"page {pw:.1f} x {ph:.1f} mm (fits " in printed, (page, printed)
