"""The printable sheet, checked as printed: the PDF rasterised at 300 dpi (pypdfium2), every face decoded by
the package's detector at its expected id and place, the code at true size, the 100 mm bar measured, nothing
drawn in the margins, no seam between black rows."""

import re

import numpy as np
import pytest

from fidtrack.vision.errors import SpecError
from fidtrack.markers.sheet import MARGIN, layout, merged_rects, prism_dimensions, write_sheet

DPI = 300
PX_PER_MM = DPI / 25.4


def _raster(pdf):
    pdfium = pytest.importorskip("pypdfium2", reason="rasterising the PDF needs pypdfium2 (the test extra)")
    doc = pdfium.PdfDocument(str(pdf))
    pages = []
    try:
        for i in range(len(doc)):
            a = np.asarray(doc[i].render(scale=DPI / 72, grayscale=True).to_numpy())
            pages.append(a[..., 0] if a.ndim == 3 else a)
    finally:
        doc.close()
    return pages


def _run_mm(profile, i):
    """Length, mm, of the dark run of the 1-D grey ``profile`` that contains index ``i``, with sub-pixel ends
    (the two edge pixels' darkness counted as fractions of a pixel)."""
    dark = profile < 128
    assert dark[i]
    a = i
    while a > 0 and dark[a - 1]:
        a -= 1
    b = i
    while b < len(dark) - 1 and dark[b + 1]:
        b += 1
    ink = 1.0 - profile.astype(float) / 255.0
    return (ink[a:b + 1].sum() + ink[a - 1] + ink[b + 1]) / PX_PER_MM


def _bar_length_mm(img):
    """The longest dark horizontal run in the page's bottom 40 mm (the scale bar's strip), mm."""
    band = img[img.shape[0] - int(40 * PX_PER_MM):]
    best = (0, 0, 0)
    for r, row in enumerate(band < 128):
        idx = np.flatnonzero(np.diff(np.r_[0, row.astype(int), 0]))
        for a, b in zip(idx[::2], idx[1::2]):
            best = max(best, (b - a, r, a))
    _, r, a = best
    return _run_mm(band[r], a)


@pytest.fixture(scope="module")
def sheet(tmp_path_factory, spec):
    out = tmp_path_factory.mktemp("sheet") / "s.pdf"
    import contextlib
    import io

    from fidtrack.vision.app.cli import main

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["markers", "--out", str(out)]) == 0
    return out, buf.getvalue(), _raster(out)


def test_reported_pages_are_the_pdf_pages(sheet, spec):
    _, printed, pages = sheet
    n = int(re.search(r"wrote (\d+) page", printed).group(1))
    assert n == len(pages) == len(layout(spec).pages)
    assert len(pages) == 13  # assembly + 4 robots x 3 pages (5 faces of 100 mm, two to an A4 page)


def test_every_face_decodes_at_its_id_place_and_true_size(sheet, spec):
    from fidtrack.vision.detect.detector import Detector

    _, _, pages = sheet
    lay = layout(spec)
    det = Detector(registry=spec)
    seen, sides = [], []
    for img, page in zip(pages, lay.pages):
        found = det.detect(img).faces
        expected = {spec.marker_id(p.robot_id, p.face_index): p for p in page.panels}
        assert sorted(f.marker_id for f in found) == sorted(expected)  # the assembly page decodes nothing
        for f in found:
            p = expected[f.marker_id]
            assert (f.robot_id, f.face_index) == (p.robot_id, p.face_index)
            centre = f.corners.mean(0) / PX_PER_MM  # mm on the page
            want = np.array([p.x + spec.face_width * 500, p.y + spec.face_height * 500])
            assert np.allclose(centre, want, atol=0.3)  # measured max 0.12 mm (the detector's corners)
            c = f.corners / PX_PER_MM
            assert c[0, 1] < c[3, 1] and c[0, 0] < c[1, 0]  # upright: TL above BL, left of TR
            # the printed code's size from the ink: along the middle of its top and left border cells
            half = spec.code_size * 500 / spec.marker_family.cells
            top, left = int((c[0, 1] + half) * PX_PER_MM), int((c[0, 0] + half) * PX_PER_MM)
            cx_, cy_ = (int(v * PX_PER_MM) for v in centre)
            sides += [_run_mm(img[top], cx_), _run_mm(img[:, left], cy_)]
            seen.append(f.marker_id)
    assert sorted(seen) == sorted(m for r in spec.robot_ids for m in spec.marker_ids(r))
    err = np.abs(np.array(sides) - spec.code_size * 1000)
    assert err.max() < 0.06, err.max()  # measured max 0.022 mm on 80 mm codes (1 px = 0.085 mm)


def test_scale_bar_is_100_mm_on_every_page(sheet):
    _, _, pages = sheet
    lengths = [_bar_length_mm(img) for img in pages]
    assert np.allclose(lengths, 100.0, atol=0.5), lengths  # measured 100.04 mm on every page


def test_nothing_in_the_margins(sheet):
    """Every mark (header, legend, panels, scale bar) lies inside the page's margins: no dark pixel within
    MARGIN - 1 mm of an edge, so nothing is cut when printed."""
    _, _, pages = sheet
    m = int((MARGIN - 1) * PX_PER_MM)
    for i, img in enumerate(pages):
        ink = img < 200
        inner = np.zeros_like(ink)
        inner[m:-m, m:-m] = True
        assert not (ink & ~inner).any(), f"page {i + 1} has ink in the margin"
        assert ink[-int((MARGIN + 15) * PX_PER_MM):].any()  # the legend and bar are there


def test_black_cells_are_one_fill_per_page(sheet, spec):
    """No seams between black rows: every black cell of a page is one path filled once, so a viewer that
    antialiases each fill on its own (cairo/poppler) has no shared edge to leave a grey line on. (pdfium and
    matplotlib's Agg show no seam even for separately filled cells, measured: 0 at 72-600 dpi, so the raster
    cannot tell; the content stream can.) Before: one fill per cell run, 60-70 per face page."""
    import zlib

    out, _, _ = sheet
    data = out.read_bytes()
    pages = []
    for raw in re.findall(rb"stream\r?\n(.*?)\r?\nendstream", data, re.DOTALL):
        try:
            text = zlib.decompress(raw)
        except zlib.error:
            continue
        if text.startswith(b"/DeviceRGB CS"):  # a page's content (glyph procedures start otherwise)
            pages.append(len(re.findall(rb"(?m)^f\*?$", text)))
    assert len(pages) == 13
    # background + one black path + one grey top triangle per panel (2 per face page)
    assert max(pages) <= 4, pages
    cells = int((spec.marker_family.code_image(0, 1) == 0).sum())
    assert cells > 30  # what separate fills would have needed per panel


def test_merged_rects_cover_the_code_exactly(spec):
    code = spec.marker_family.code_image(7, 1)
    img = np.full(code.shape, 255, np.uint8)
    for x, y, w, h in merged_rects(code == 0, 0.0, 0.0, 1.0):
        assert (img[int(y):int(y + h), int(x):int(x + w)] == 255).all()  # no overlap
        img[int(y):int(y + h), int(x):int(x + w)] = 0
    np.testing.assert_array_equal(img, code)


def test_small_faces_share_pages_and_robots_stay_together(spec):
    small = spec.with_(face_width=0.03, face_height=0.03, code_size=0.024, robot_ids=tuple(range(8)))
    lay = layout(small, "letter")
    face_pages = [p for p in lay.pages if p.kind == "faces"]
    assert any(len(p.robots) > 1 for p in face_pages)
    for r in small.robot_ids:
        assert sum(r in p.robots for p in face_pages) == 1  # never split
    assert len(face_pages) < len(small.robot_ids)


def test_letter_and_svg(tmp_path, spec):
    res = write_sheet(spec.with_(robot_ids=(0,)), tmp_path / "s.pdf", paper="letter")
    data = res.files[0].read_bytes()
    boxes = re.findall(rb"/MediaBox \[ ?0 0 ([\d.]+) ([\d.]+) ?\]", data)
    assert len(boxes) == res.pages == 4
    assert all(abs(float(w) - 612) < 0.1 and abs(float(h) - 792) < 0.1 for w, h in boxes)
    m = int((MARGIN - 1) * PX_PER_MM)
    for img in _raster(res.files[0]):  # letter pages: the bar true, nothing in the margins
        assert abs(_bar_length_mm(img) - 100.0) < 0.5  # measured 100.04 mm
        ink = img < 200
        assert not ink[:m].any() and not ink[-m:].any() and not ink[:, :m].any() and not ink[:, -m:].any()
    svg = write_sheet(spec.with_(robot_ids=(0,)), tmp_path / "s.svg")
    assert len(svg.files) == svg.pages == 4
    head = svg.files[0].read_text()[:2000]
    assert re.search(r'width="595\.2\d*pt" height="841\.8\d*pt"', head)


def test_assembly_numbers_from_the_geometry(spec):
    """Across flats from the face frames' positions (the structure's own geometry), not the apothem formula."""
    d = prism_dimensions(spec)
    apothems = [np.linalg.norm(spec.face_frame(f)[:2, 3]) for f in range(spec.faces_per_robot)]
    assert d["across_flats"] == pytest.approx(2000 * np.mean(apothems), abs=1e-9)
    assert d["across_flats"] == pytest.approx(241.42, abs=0.01)  # 100 mm octagon: 100 (1 + sqrt 2)
    assert d["centre_height"] == pytest.approx(spec.face_frame(0)[2, 3] * 1000)


def test_bad_format_and_paper(tmp_path, spec):
    with pytest.raises(SpecError, match="svg or .pdf"):
        write_sheet(spec, tmp_path / "sheet.png")
    with pytest.raises(SpecError, match="unknown paper"):
        layout(spec, "a3")
    with pytest.raises(SpecError, match="does not fit"):
        layout(spec.with_(face_width=0.3, face_height=0.3, code_size=0.24))
