"""Printable sheets that build a robot: every face of a structure at true scale, and how to assemble the prism.

Page 1 is the assembly page: the prism's dimensions (side, across flats,
across corners, face panel and code sizes, face centre height), a top view
with the polygon's side numbers, which face goes on which side, and the
robot's forward axis, all computed from the :class:`StructureSpec` (nothing
retyped). The pages after it carry the face panels, grouped by robot: a
robot whose faces fit on one page is never split, several robots share a page
where they fit, and a robot too large for one page starts on a page of its own.

Every page has the same frame inside the margins: a header (what the sheet
is, how to print), a 100 mm scale bar and a legend (structure, page, robots
on the page). Each panel carries a "top" mark outside its code (a grey
triangle in the quiet zone when that is at least 3 mm wide, and the word
"top" above the cut line), and its label (id, robot, face, side) under it.

All black cells of a page are one filled path (runs merged into rectangles,
one fill operation), so a rasteriser leaves no seams between black rows.
The figure is sized in inches, so 1 mm prints as 1 mm at 100 % ("actual
size"). PDF is multi-page; SVG is one file per page (``name.svg``,
``name-2.svg`` ...), drawn by the same code.
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fidtrack.vision.errors import SpecError
from .structure import StructureSpec

#: paper sizes (width, height), mm, portrait
PAPER = {"a4": (210.0, 297.0), "letter": (215.9, 279.4)}
A4 = PAPER["a4"]
MARGIN = 10.0  # mm: nothing is drawn closer to the page edge
_GAP = 6.0  # mm between panel columns and between robot blocks
_ROW_GAP = 4.0  # mm between panel rows
_HEADER = 13.0  # mm: title and how to print
_FOOTER = 13.0  # mm: scale bar and legend
_ROBOT_HEAD = 5.0  # mm: "robot r: ids a-b" above a robot's panels
_TOP_TEXT = 3.5  # mm above each panel: the word "top"
_LABEL = 6.0  # mm under each panel: two label lines
_MM_PER_PT = 25.4 / 72
_EM = 0.62  # mean glyph width of DejaVu Sans, em (digits 0.64, lower case ~0.55): a safe wrap estimate
SCALE_BAR_MM = 100.0
_BAR_STRIP = 0.8  # mm: the bar's solid top strip (what is measured), 10 mm segments under it
_BAR_SEG = 2.0


def text_width(s: str, size_pt: float) -> float:
    """Estimated width in mm of ``s`` set at ``size_pt`` points (used to wrap and to space labels)."""
    return len(s) * _EM * size_pt * _MM_PER_PT


def wrap(s: str, width_mm: float, size_pt: float) -> list[str]:
    """``s`` broken into lines no wider than ``width_mm`` at ``size_pt`` (by :func:`text_width`)."""
    chars = max(10, int(width_mm / (_EM * size_pt * _MM_PER_PT)))
    return textwrap.wrap(s, chars) or [""]


# ------------------------------------------------------------------ black cells
def black_runs(black: np.ndarray, x0: float, y0: float, cell: float) -> list[tuple[float, float, float, float]]:
    """Rectangles (x, y, w, h) covering the True cells of ``black`` (rows, cols), each row's runs merged, for a
    code whose top-left cell is at (x0, y0) with cells of side ``cell`` (any unit)."""
    rects = []
    for i, row in enumerate(np.asarray(black, bool)):
        j, n = 0, len(row)
        while j < n:
            if row[j]:
                k = j
                while k < n and row[k]:
                    k += 1
                rects.append((x0 + j * cell, y0 + i * cell, (k - j) * cell, cell))
                j = k
            else:
                j += 1
    return rects


def merged_rects(black: np.ndarray, x0: float, y0: float, cell: float) -> list[tuple[float, float, float, float]]:
    """Like :func:`black_runs`, with runs of equal span in consecutive rows merged into one taller rectangle."""
    black = np.asarray(black, bool)
    open_: dict[tuple[int, int], list[int]] = {}  # (j, k) -> [first row, rows]
    done = []
    for i, row in enumerate(black):
        spans, j, n = set(), 0, len(row)
        while j < n:
            if row[j]:
                k = j
                while k < n and row[k]:
                    k += 1
                spans.add((j, k))
                j = k
            else:
                j += 1
        for key in list(open_):
            if key not in spans:
                done.append((key, *open_.pop(key)))
        for key in spans:
            if key in open_:
                open_[key][1] += 1
            else:
                open_[key] = [i, 1]
    done += [(key, *v) for key, v in open_.items()]
    return [(x0 + j * cell, y0 + i * cell, (k - j) * cell, rows * cell) for (j, k), i, rows in sorted(done)]


def face_rects(spec: StructureSpec, robot_id: int, face_index: int, x0: float, y0: float):
    """Black rectangles (x, y, w, h), mm, of one face panel whose top-left corner is at (x0, y0) mm."""
    fam = spec.marker_family
    code = fam.code_image(spec.marker_id(robot_id, face_index), 1)
    cell = spec.code_size * 1000 / fam.cells
    ox = x0 + (spec.face_width - spec.code_size) * 500
    oy = y0 + (spec.face_height - spec.code_size) * 500
    return merged_rects(code == 0, ox, oy, cell)


# ------------------------------------------------------------------ layout
@dataclass(frozen=True)
class Panel:
    """One face panel on a page: top-left corner (x, y) of the panel, mm from the page's top-left."""

    robot_id: int
    face_index: int
    x: float
    y: float


@dataclass
class Page:
    """One page: ``kind`` ``"assembly"`` or ``"faces"``; the panels and robot headings on it."""

    kind: str
    panels: list[Panel] = field(default_factory=list)
    headings: list[tuple[float, float, str]] = field(default_factory=list)  # (x, y, text), mm

    @property
    def robots(self) -> list[int]:
        return sorted({p.robot_id for p in self.panels})


@dataclass(frozen=True)
class Layout:
    """The sheet: paper size (mm), the pages in order, and the panel cell size (mm)."""

    paper: tuple[float, float]
    pages: list[Page]
    cell_w: float
    cell_h: float


def face_label(spec: StructureSpec, r: int, f: int) -> tuple[str, str]:
    """The two label lines under a panel."""
    k = spec.faces[f]
    return (f"id {spec.marker_id(r, f)}: robot {r}, face {f}",
            f"side {k} ({math.degrees(spec.side_angle(k)):.0f} deg)")


def layout(spec: StructureSpec, paper: str = "a4") -> Layout:
    """Place every face of every robot on pages of ``paper`` (``"a4"`` or ``"letter"``).

    Raises
    ------
    SpecError
        Unknown paper, or a face panel larger than the printable area.
    """
    if paper not in PAPER:
        raise SpecError(f"unknown paper {paper!r}; use {' or '.join(PAPER)}")
    pw, ph = PAPER[paper]
    fw, fh = spec.face_width * 1000, spec.face_height * 1000
    label_w = max(text_width(s, 6.0) for r in spec.robot_ids[:1] for s in face_label(spec, r, 0)) + 2
    cell_w = max(fw, label_w)
    cell_h = _TOP_TEXT + fh + _LABEL
    x0, y0 = MARGIN, MARGIN + _HEADER
    cw, ch = pw - 2 * MARGIN, ph - 2 * MARGIN - _HEADER - _FOOTER
    if cell_w > cw or _ROBOT_HEAD + cell_h > ch:
        raise SpecError(f"a {fw:.0f} x {fh:.0f} mm face does not fit a {paper} page with its {MARGIN:.0f} mm "
                        "margins, label and scale bar")
    cols_max = max(1, int((cw + _GAP) // (cell_w + _GAP)))
    n = spec.faces_per_robot
    cols = min(n, cols_max)
    rows = math.ceil(n / cols)
    block_w = cols * cell_w + (cols - 1) * _GAP
    block_h = _ROBOT_HEAD + rows * cell_h + (rows - 1) * _ROW_GAP
    rows_per_page = max(1, int((ch - _ROBOT_HEAD + _ROW_GAP) // (cell_h + _ROW_GAP)))
    pages = [Page("assembly")]
    cur: Page | None = None
    sx = sy = shelf_h = 0.0  # shelf packing inside the content area (offsets from its top-left)

    def new_page() -> Page:
        p = Page("faces")
        pages.append(p)
        return p

    for r in spec.robot_ids:
        ids = spec.marker_ids(r)
        head = f"robot {r}: ids {ids[0]}-{ids[-1]}"
        if block_h <= ch:  # the whole robot on one page
            if cur is None:
                cur, sx, sy, shelf_h = new_page(), 0.0, 0.0, 0.0
            elif sx + block_w > cw + 1e-9:  # the shelf is full: the next shelf, or the next page
                if sy + shelf_h + _GAP + block_h <= ch + 1e-9:
                    sx, sy, shelf_h = 0.0, sy + shelf_h + _GAP, 0.0
                else:
                    cur, sx, sy, shelf_h = new_page(), 0.0, 0.0, 0.0
            cur.headings.append((x0 + sx, y0 + sy, head))
            for f in range(n):
                row, col = divmod(f, cols)
                cur.panels.append(Panel(r, f, x0 + sx + col * (cell_w + _GAP) + (cell_w - fw) / 2,
                                        y0 + sy + _ROBOT_HEAD + row * (cell_h + _ROW_GAP) + _TOP_TEXT))
            sx += block_w + _GAP
            shelf_h = max(shelf_h, block_h)
        else:  # larger than a page: its own pages, rows_per_page rows each
            for p0 in range(0, rows, rows_per_page):
                cur = new_page()
                first = p0 * cols
                last = min(n, (p0 + rows_per_page) * cols) - 1
                cur.headings.append((x0, y0, f"{head} (faces {first}-{last} of 0-{n - 1})"))
                for f in range(first, last + 1):
                    row, col = divmod(f - first, cols)
                    cur.panels.append(Panel(r, f, x0 + col * (cell_w + _GAP) + (cell_w - fw) / 2,
                                            y0 + _ROBOT_HEAD + row * (cell_h + _ROW_GAP) + _TOP_TEXT))
            cur = None  # the next robot starts on a new page
    return Layout((pw, ph), pages, cell_w, cell_h)


# ------------------------------------------------------------------ the prism's numbers
def prism_dimensions(spec: StructureSpec) -> dict:
    """The assembly numbers, mm (from the spec's geometry): ``side``, ``across_flats`` (2 x apothem),
    ``across_corners``, ``face_w``, ``face_h``, ``code``, ``centre_height``, ``face_bottom``, ``face_top``."""
    s = spec.face_width * 1000
    return {"side": s, "across_flats": 2 * spec.apothem * 1000,
            "across_corners": s / math.sin(math.pi / spec.sides),
            "face_w": s, "face_h": spec.face_height * 1000, "code": spec.code_size * 1000,
            "centre_height": spec.center_height * 1000,
            "face_bottom": (spec.center_height - spec.face_height / 2) * 1000,
            "face_top": (spec.center_height + spec.face_height / 2) * 1000}


def polygon_vertices(spec: StructureSpec) -> np.ndarray:
    """(sides, 2) polygon vertices in the robot frame B (x forward, y left), metres: vertex k ends side k
    (counter-clockwise), from each side's outward normal and the apothem."""
    out = []
    for k in range(spec.sides):
        phi = spec.side_angle(k)
        n = np.array([math.cos(phi), math.sin(phi)])
        t = np.array([-n[1], n[0]])  # counter-clockwise along the side
        out.append(spec.apothem * n + spec.face_width / 2 * t)
    return np.array(out)


# ------------------------------------------------------------------ drawing
def _header_lines(spec: StructureSpec, paper: str) -> tuple[str, str]:
    title = (f"fidtrack {spec.name}: {spec.family}, code {spec.code_size * 1000:.1f} mm, "
             f"face panel {spec.face_width * 1000:.1f} x {spec.face_height * 1000:.1f} mm, "
             f"{len(spec.robot_ids)} robot(s) x {spec.faces_per_robot} faces")
    how = (f"Print on {paper} at 100 % (actual size), not 'fit to page', and check the 100 mm bar. Cut along the "
           "dashed lines; glue each panel on the side its label names, its top mark up (assembly: page 1).")
    return title, how


class _Canvas:
    """The drawing commands of one page, in mm from the page's top-left, onto a matplotlib axes."""

    def __init__(self, ax):
        self.ax = ax
        self.black: list[tuple[float, float, float, float]] = []

    def text(self, x, y, s, size=6.0, **kw):
        kw.setdefault("va", "top")
        self.ax.text(x, y, s, fontsize=size, family="DejaVu Sans", **kw)

    def rect(self, x, y, w, h, **kw):
        from matplotlib.patches import Rectangle

        self.ax.add_patch(Rectangle((x, y), w, h, **kw))

    def flush_black(self):
        """Every black rectangle collected, as one path filled once (no seams between rectangles)."""
        add_black_path(self.ax, self.black)
        self.black = []


def add_black_path(ax, rects) -> None:
    """Rectangles ``(x, y, w, h)`` added to ``ax`` as one black path, filled once: all subpaths have the same
    orientation, so the nonzero rule fills their union and no shared edge is antialiased twice."""
    if not rects:
        return
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MPath

    verts, codes = [], []
    for x, y, w, h in rects:
        verts += [(x, y), (x + w, y), (x + w, y + h), (x, y + h), (x, y)]
        codes += [MPath.MOVETO, MPath.LINETO, MPath.LINETO, MPath.LINETO, MPath.CLOSEPOLY]
    ax.add_patch(PathPatch(MPath(verts, codes), fc="black", ec="none", lw=0))


def draw_frame(c: _Canvas, page_wh, lines_top: list[str], legend: str) -> None:
    """Header lines at the top and the scale bar plus ``legend`` at the bottom, all inside the margins."""
    pw, ph = page_wh
    cw = pw - 2 * MARGIN
    y = MARGIN
    for i, s in enumerate(lines_top):
        size = 7.5 if i == 0 else 6.0
        for line in wrap(s, cw, size):
            c.text(MARGIN, y, line, size=size)
            y += size * _MM_PER_PT * 1.3
    draw_scale_bar(c, MARGIN, ph - MARGIN - _FOOTER + 2.0)
    yl = ph - MARGIN - _FOOTER + 2.0 + _BAR_STRIP + _BAR_SEG + 2.0
    for line in wrap(legend, cw, 6.0)[:3]:
        c.text(MARGIN, yl, line, size=6.0)
        yl += 6.0 * _MM_PER_PT * 1.3


def draw_scale_bar(c: _Canvas, x: float, y: float) -> None:
    """A 100 mm bar with its top-left at (x, y) mm: a solid strip 100 mm long (the length to check) over
    ten 10 mm segments, alternately black and white, and the words "100 mm" to its right."""
    c.black.append((x, y, SCALE_BAR_MM, _BAR_STRIP))
    for k in range(0, 10, 2):
        c.black.append((x + 10 * k, y + _BAR_STRIP, 10.0, _BAR_SEG))
    c.rect(x + 90, y + _BAR_STRIP, 10.0, _BAR_SEG, fill=False, ec="black", lw=0.3)
    c.text(x + SCALE_BAR_MM + 3, y - 0.3, "100 mm (check: print at 100 %)", size=6.0)


def _draw_faces(c: _Canvas, spec: StructureSpec, page: Page) -> None:
    fw, fh = spec.face_width * 1000, spec.face_height * 1000
    q = (spec.face_height - spec.code_size) * 500  # quiet zone above the code, mm
    for x, y, s in page.headings:
        c.text(x, y, s, size=7.0, weight="bold")
    for p in page.panels:
        c.rect(p.x, p.y, fw, fh, fill=False, ec="#888888", lw=0.5, ls=(0, (4, 3)))
        c.black += face_rects(spec, p.robot_id, p.face_index, p.x, p.y)
        c.text(p.x + fw / 2, p.y - 0.6, "top", size=6.0, ha="center", va="bottom", color="#555555")
        if q >= 3.0:  # a grey triangle in the outer part of the quiet zone, pointing up
            from matplotlib.patches import Polygon

            h = min(0.35 * q, 3.0)
            tx, ty = p.x + fw / 2, p.y + 0.12 * q
            c.ax.add_patch(Polygon([(tx, ty), (tx + 0.6 * h, ty + h), (tx - 0.6 * h, ty + h)], closed=True,
                                   fc="#999999", ec="none"))
        l1, l2 = face_label(spec, p.robot_id, p.face_index)
        c.text(p.x + fw / 2, p.y + fh + 1.0, l1, size=6.0, ha="center")
        c.text(p.x + fw / 2, p.y + fh + 1.0 + 6.0 * _MM_PER_PT * 1.3, l2, size=6.0, ha="center")


def _draw_assembly(c: _Canvas, spec: StructureSpec, page_wh) -> None:
    """Dimensions on the left, the top view below them (scaled to fit, its scale printed)."""
    pw, ph = page_wh
    d = prism_dimensions(spec)
    n = spec.sides
    x, y = MARGIN, MARGIN + _HEADER
    c.text(x, y, f"Assembly: a regular {n}-sided prism carrying {spec.faces_per_robot} faces", size=9.0,
           weight="bold")
    y += 6.0
    sides = ", ".join(f"face {f} on side {k}" for f, k in enumerate(spec.faces))
    rows = [
        f"side length (= face panel width): {d['side']:.1f} mm",
        f"across flats (between opposite sides, 2 x apothem): {d['across_flats']:.1f} mm",
        f"across corners: {d['across_corners']:.1f} mm",
        f"face panel: {d['face_w']:.1f} mm wide x {d['face_h']:.1f} mm high; code (black square) {d['code']:.1f} mm",
        (f"face centre height above the ground: {d['centre_height']:.1f} mm "
         f"(panels from {d['face_bottom']:.1f} mm to {d['face_top']:.1f} mm)"),
        f"populated sides: {sides}",
        ("The prism's axis stands over the robot's centre (origin of the body frame: on the ground under the "
         "centre); side 0 faces forward and the side numbers run counter-clockwise seen from above. Every panel "
         "is upright: its top mark up, the code's top edge horizontal."),
        "Robot r carries ids " + ", ".join(f"{spec.marker_ids(r)[0]}-{spec.marker_ids(r)[-1]} (robot {r})"
                                           for r in spec.robot_ids[:6])
        + (" ..." if len(spec.robot_ids) > 6 else "") + f"; id = robot x {spec.faces_per_robot} + face.",
    ]
    for s in rows:
        for line in wrap(s, pw - 2 * MARGIN, 7.0):
            c.text(x, y, line, size=7.0)
            y += 7.0 * _MM_PER_PT * 1.35
    # the top view: B's x (forward) up the page, B's y (left) to the page's left
    y += 4.0
    avail_w, avail_h = pw - 2 * MARGIN, ph - MARGIN - _FOOTER - y - 6.0
    V = polygon_vertices(spec) * 1000  # mm, robot frame
    R = float(np.max(np.linalg.norm(V, axis=1)))
    ext = 2 * R + 36.0  # side numbers and face labels outside the polygon
    scale = next((s for s in (1.0, 0.5, 0.25, 0.2, 0.1, 0.05) if ext * s <= min(avail_w, avail_h)), 0.02)
    cx, cy = pw / 2, y + avail_h / 2

    def to_page(p):
        p = np.asarray(p, float)
        return np.stack([cx - p[..., 1] * scale, cy - p[..., 0] * scale], -1)

    from matplotlib.patches import FancyArrowPatch, Polygon

    P = to_page(V)
    c.ax.add_patch(Polygon(P, closed=True, fill=False, ec="black", lw=0.6))
    c.text(MARGIN, y, f"Top view, scale 1:{1 / scale:g} (robot forward up the page)", size=7.0, weight="bold")
    for k in range(n):
        a, b = V[k - 1], V[k]  # side k runs from vertex k-1 to vertex k
        phi = spec.side_angle(k)
        nrm = np.array([math.cos(phi), math.sin(phi)])
        mid = (a + b) / 2
        if k in spec.faces:
            f = spec.faces.index(k)
            pa, pb = to_page(a), to_page(b)
            c.ax.plot([pa[0], pb[0]], [pa[1], pb[1]], color="black", lw=3.0, solid_capstyle="butt")
            fx, fy = to_page(mid - nrm * 12.0 / scale)
            c.text(fx, fy, f"face {f}", size=6.0, ha="center", va="center")
        sx_, sy_ = to_page(mid + nrm * 7.0 / scale)
        c.text(sx_, sy_, f"side {k}", size=6.5, ha="center", va="center", color="#333333")
    o = to_page([0.0, 0.0])
    L = 0.55 * spec.apothem * 1000
    for tip, name in ((to_page([L, 0.0]), "x: forward"), (to_page([0.0, 0.6 * L]), "y: left")):
        c.ax.add_patch(FancyArrowPatch(tuple(o), tuple(tip), arrowstyle="-|>", mutation_scale=8, lw=0.8,
                                       color="#c00000"))
        c.text(tip[0], tip[1] - 1.0, name, size=6.5, ha="center", va="bottom", color="#c00000")
    c.text(o[0] + 1.5, o[1] + 1.0, "robot centre", size=6.0, color="#c00000")


@dataclass(frozen=True)
class SheetResult:
    """What :func:`write_sheet` wrote: the files, and the number of pages (PDF: pages of the one file)."""

    files: list[Path]
    pages: int
    layout: Layout


def _render(spec: StructureSpec, lay: Layout, paper: str):
    """One matplotlib figure per page, in order (a generator; each figure is closed after use)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pw, ph = lay.paper
    title, how = _header_lines(spec, paper)
    N = len(lay.pages)
    for i, page in enumerate(lay.pages):
        with matplotlib.rc_context({"path.simplify": False}):
            fig = plt.figure(figsize=(pw / 25.4, ph / 25.4))
            ax = fig.add_axes((0, 0, 1, 1))
            ax.set_xlim(0, pw)
            ax.set_ylim(ph, 0)
            ax.axis("off")
            c = _Canvas(ax)
            if page.kind == "assembly":
                _draw_assembly(c, spec, lay.paper)
                what = "assembly"
            else:
                _draw_faces(c, spec, page)
                what = "robot(s) " + ", ".join(str(r) for r in page.robots)
            draw_frame(c, lay.paper, [title, how],
                       f"{spec.name} ({spec.family}) - page {i + 1} of {N}: {what}")
            c.flush_black()
            yield fig
            plt.close(fig)


#: the Creator in the metadata of every sheet written (how ``fidtrack markers`` tells its own files)
CREATOR = "fidtrack markers"


def write_pdf(spec: StructureSpec, path: str | Path, paper: str = "a4") -> SheetResult:
    """Write the sheet as one multi-page PDF at true scale."""
    from matplotlib.backends.backend_pdf import PdfPages

    lay = layout(spec, paper)
    path = Path(path)
    with PdfPages(path, metadata={"Creator": CREATOR}) as pdf:
        for fig in _render(spec, lay, paper):
            pdf.savefig(fig)
    return SheetResult([path], len(lay.pages), lay)


def write_svg(spec: StructureSpec, path: str | Path, paper: str = "a4") -> SheetResult:
    """Write one SVG per page (``name.svg``, ``name-2.svg`` ...)."""
    lay = layout(spec, paper)
    path = Path(path)
    out = []
    for p, fig in enumerate(_render(spec, lay, paper)):
        target = path if p == 0 else path.with_name(f"{path.stem}-{p + 1}{path.suffix}")
        fig.savefig(target, format="svg", metadata={"Creator": CREATOR})
        out.append(target)
    return SheetResult(out, len(lay.pages), lay)


def write_sheet(spec: StructureSpec, path: str | Path, paper: str = "a4") -> SheetResult:
    """Printable sheet, format from the suffix (``.svg`` or ``.pdf``), on ``paper`` (``a4`` or ``letter``)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".svg":
        return write_svg(spec, path, paper)
    if suffix == ".pdf":
        return write_pdf(spec, path, paper)
    raise SpecError(f"sheet format must be .svg or .pdf, got {Path(path).name!r}")
