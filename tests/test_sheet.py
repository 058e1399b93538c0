import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from markers.errors import SpecError
from markers.sheet import write_sheet


def test_svg_true_scale_ids_and_cut_lines(tmp_path, spec):
    files = write_sheet(spec, tmp_path / "sheet.svg")
    faces = len(spec.robot_ids) * spec.faces_per_robot
    cut, black, labels = [], 0, []
    for f in files:
        root = ET.parse(f).getroot()
        assert root.get("width") == "210.0mm" and root.get("viewBox") == "0 0 210.0 297.0"
        for r in root.iter("{http://www.w3.org/2000/svg}rect"):
            if r.get("stroke-dasharray"):
                cut.append((float(r.get("width")), float(r.get("height"))))
            elif r.get("fill") == "black":
                black += 1
        labels += [t.text for t in root.iter("{http://www.w3.org/2000/svg}text") if t.text.startswith("id ")]
    assert len(cut) == faces
    np.testing.assert_allclose(cut, [(100.0, 100.0)] * faces)  # 0.10 m faces at 1 mm per unit
    assert black > faces * 8
    ids = sorted(int(re.match(r"id (\d+)", s).group(1)) for s in labels)
    assert ids == sorted(spec.marker_id(r, f) for r in spec.robot_ids for f in range(spec.faces_per_robot))


def test_svg_code_cells_match_the_code(tmp_path, spec):
    """Rasterising the first face's black rectangles gives back its code image."""
    small = spec.with_(robot_ids=(0,))
    f = write_sheet(small, tmp_path / "one.svg")[0]
    root = ET.parse(f).getroot()
    rects = list(root.iter("{http://www.w3.org/2000/svg}rect"))
    frame = next(r for r in rects if r.get("stroke-dasharray"))
    x0, y0 = float(frame.get("x")), float(frame.get("y"))
    cell = spec.code_size * 1000 / spec.marker_family.cells
    img = np.full((8, 8), 255, np.uint8)
    for r in rects:
        if r.get("fill") != "black":
            continue
        x, y, w = float(r.get("x")) - x0 - 10, float(r.get("y")) - y0 - 10, float(r.get("width"))
        if not (0 <= x < 80 and 0 <= y < 80):
            break  # next face
        j, i = int(round(x / cell)), int(round(y / cell))
        img[i, j:j + int(round(w / cell))] = 0
    np.testing.assert_array_equal(img, spec.marker_family.code_image(0, 1))


def test_pdf_page_size(tmp_path, spec):
    p = write_sheet(spec, tmp_path / "sheet.pdf")[0]
    data = p.read_bytes()
    assert data.startswith(b"%PDF")
    boxes = re.findall(rb"/MediaBox \[ ?0 0 ([\d.]+) ([\d.]+) ?\]", data)
    assert boxes and all(abs(float(w) - 595.28) < 0.1 and abs(float(h) - 841.89) < 0.1 for w, h in boxes)


def test_bad_format(tmp_path, spec):
    with pytest.raises(SpecError, match="svg or .pdf"):
        write_sheet(spec, tmp_path / "sheet.png")
