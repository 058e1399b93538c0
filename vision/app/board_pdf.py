"""A printable ChArUco board: a one-page PDF at true scale, with a 100 mm scale bar and its parameters.

Everything on the page is vector (black rectangles in millimetres on a figure
sized in inches), so a square prints at exactly ``square_length`` when the
page is printed at 100 % ("actual size"). The rectangles come from OpenCV's
board geometry (``CharucoBoard.getObjPoints`` and the dictionary's marker
bits); :func:`board_rects` rasterised equals ``CharucoBoard.generateImage``
(tested).

A board that fits the page only turned by 90 degrees is drawn turned (the
board file is unchanged: its frame follows the squares, not the page).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fidtrack.vision.errors import UsageError
from fidtrack.markers.sheet import add_black_path, black_runs
from fidtrack.vision.camera.calibration import BoardSpec

PAPER = {"a4": (210.0, 297.0), "letter": (215.9, 279.4)}  # mm, portrait
MARGIN = 7.5  # mm, at least, around the board (printers leave 3-5 mm; 7.5 lets the default 245 x 175 mm board
#              print upright on landscape A4 with its caption band)
BAND = 20.0  # mm under the board: scale bar and caption

#: the Creator in the board PDF's metadata (how `fidtrack calibrate board` tells its own files)
CREATOR = "fidtrack calibrate board"


def board_rects(board: BoardSpec) -> list[tuple[float, float, float, float]]:
    """Black rectangles ``(x, y, w, h)`` of the board in millimetres, board frame (x right, y down).

    Chessboard squares whose colour OpenCV draws black, plus the black cells
    of every marker (one-cell black border included), runs of a row merged.
    """
    import cv2

    s = board.square_length * 1000
    cvb = board.cv_board()
    probe = 100  # texels per square: its corner texel lies in the quiet margin of a white square
    img = cvb.generateImage((board.squares_x * probe, board.squares_y * probe), marginSize=0, borderBits=1)
    rects = []
    for r in range(board.squares_y):
        for c in range(board.squares_x):
            if img[r * probe, c * probe] < 128:
                rects.append((c * s, r * s, s, s))
    bits = int(board.cv_dictionary().markerSize) + 2
    for mid, pts in zip(np.asarray(cvb.getIds()).reshape(-1), cvb.getObjPoints()):
        pts = np.asarray(pts, float).reshape(4, 3) * 1000
        x0, y0 = pts[:, 0].min(), pts[:, 1].min()
        cell = (pts[:, 0].max() - x0) / bits
        code = cv2.aruco.generateImageMarker(board.cv_dictionary(), int(mid), bits, borderBits=1)
        rects += black_runs(code < 128, x0, y0, cell)
    return rects


def layout(board: BoardSpec, paper: str) -> tuple[tuple[float, float], bool, tuple[float, float]]:
    """Page size (w, h) mm, whether the board is turned by 90 degrees, and its top-left on the page (mm).

    The board is printed upright (its frame's origin, the top-left chessboard corner, top left on the
    page; x to the right, y down) on a portrait page or else a landscape one; turned (origin top right, x
    down the page) only when it fits neither way upright. The origin and the axes are marked on the print.

    Raises
    ------
    UsageError
        The board does not fit the paper with its margins, scale bar and caption.
    """
    if paper not in PAPER:
        raise UsageError(f"unknown paper {paper!r}; use {' or '.join(PAPER)}")
    W, H = (v * 1000 for v in board.size_m)
    # the board upright (its origin top left, x to the right, as `calibrate mount --board-x/--board-yaw` are
    # measured) on a portrait or a landscape page first; turned by 90 degrees only where it fits no other way
    for turned in (False, True):
        for page in (PAPER[paper], PAPER[paper][::-1]):
            bw, bh = (H, W) if turned else (W, H)
            if bw + 2 * MARGIN <= page[0] + 1e-6 and bh + 2 * MARGIN + BAND <= page[1] + 1e-6:  # 1e-6: float sums
                x0 = (page[0] - bw) / 2
                y0 = max(MARGIN, (page[1] - bh - BAND) / 2)
                return page, turned, (x0, y0)
    pw, ph = PAPER[paper]
    raise UsageError(f"a {W:.0f} x {H:.0f} mm board does not fit {paper} ({pw:.0f} x {ph:.0f} mm) with "
                     f"{MARGIN:.0f} mm margins and a {BAND:.0f} mm caption; use a smaller --square "
                     f"or fewer --squares")


def caption(board: BoardSpec, yaml_name: str) -> list[str]:
    """The two caption lines under the scale bar: the board's parameters, and how to check the print."""
    what = (f"fidtrack ChArUco board: {board.squares_x} x {board.squares_y} squares of "
            f"{board.square_length * 1000:.1f} mm, markers {board.marker_length * 1000:.1f} mm, {board.dictionary}"
            f"{', legacy pattern' if board.legacy_pattern else ''}; board file {yaml_name}")
    check = ("Print at 100 % (actual size). Check: the bar is 100 mm and a square "
             f"{board.square_length * 1000:.1f} mm; if not, put the measured square in {yaml_name}. "
             "Glue flat on a rigid board.")
    return [what, check]


def _origin_mark(ax, turned: bool, x0: float, y0: float, H: float) -> None:
    """The board frame's origin and axes, drawn 2.5 mm outside the board (for ``calibrate mount``, which is
    told where this corner lies on the ground and where the x axis points)."""
    from matplotlib.patches import FancyArrowPatch

    o = np.array([x0 + H, y0]) if turned else np.array([x0, y0])  # board (0, 0) on the page
    ex = np.array([0.0, 1.0]) if turned else np.array([1.0, 0.0])  # board x on the page
    ey = np.array([-1.0, 0.0]) if turned else np.array([0.0, 1.0])  # board y on the page
    off, L = 2.5, 14.0
    for d, n, name in ((ex, -ey, "x"), (ey, -ex, "y")):
        a = o + off * n
        b = a + L * d
        ax.add_patch(FancyArrowPatch(tuple(a), tuple(b), arrowstyle="-|>", mutation_scale=6, lw=0.6,
                                     color="#b00000"))
        t = b + 2.0 * d
        ax.text(t[0], t[1], name, ha="center", va="center", fontsize=6, color="#b00000", family="sans-serif")
    ax.text(o[0], o[1] - off - 1.5, "origin", ha="center", va="bottom", fontsize=5.5, color="#b00000",
            family="sans-serif")


def write_board_pdf(board: BoardSpec, path: str | Path, paper: str = "a4", yaml_name: str = "board.yaml") -> Path:
    """Write the board as a one-page PDF at true scale; returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    page, turned, (x0, y0) = layout(board, paper)
    W, H = (v * 1000 for v in board.size_m)
    bh = W if turned else H
    fig = plt.figure(figsize=(page[0] / 25.4, page[1] / 25.4))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, page[0])
    ax.set_ylim(page[1], 0)
    ax.axis("off")
    rects = []
    for x, y, w, h in board_rects(board):
        if turned:  # board x runs down the page, board y to the left
            x, y, w, h = x0 + H - y - h, y0 + x, h, w
        else:
            x, y = x0 + x, y0 + y
        rects.append((x, y, w, h))
    add_black_path(ax, rects)  # one fill: no seams between touching squares and cells
    _origin_mark(ax, turned, x0, y0, H)
    # 100 mm scale bar: 10 mm segments alternating black and white inside a thin outline
    sx, sy = (page[0] - 100) / 2, y0 + bh + 5
    for k in range(10):
        ax.add_patch(Rectangle((sx + 10 * k, sy), 10, 2.5, fc="black" if k % 2 == 0 else "white", ec="none"))
    ax.add_patch(Rectangle((sx, sy), 100, 2.5, fill=False, ec="black", lw=0.4))
    ax.text(sx + 50, sy + 5.5, "100 mm", ha="center", va="center", fontsize=6, family="sans-serif")
    for i, line in enumerate(caption(board, yaml_name)):
        ax.text(page[0] / 2, sy + 9.5 + 3.2 * i, line, ha="center", va="center", fontsize=5.5, family="sans-serif")
    path = Path(path)
    fig.savefig(path, format="pdf", metadata={"Creator": CREATOR})
    plt.close(fig)
    return path
