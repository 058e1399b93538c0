"""Verifying a marker where it is predicted: its code cells read through the homography of a refined quad
and compared with the code that marker carries.

The ROI search of :mod:`fidtrack.vision.pipeline` refines a tracked face's predicted corners directly on the image
(:func:`fidtrack.vision.detect.refine.refine_quads`) and then asks: is the code inside that quad the one this marker
id carries? No quad search, no decoding against the whole dictionary: one known code, compared cell by cell.

**Reading.** The quad's corners (TL, TR, BR, BL, the outer corners of the black border) are the images of
the code square's corners ``(0, 0), (c, 0), (c, c), (0, c)`` in cell units (``c = bits + 2`` cells across,
border included); the homography through them (in closed form, :func:`square_to_quads`) maps each cell's
2 x 2 sample points at
``(j + 0.5 +- 0.25, i + 0.5 +- 0.25)`` into the image, where they are read bilinearly (OpenCV pixel
centres); a cell's value is the mean of its four samples (the middle half of the cell, clear of the blur
across its edges).

**The test** (:func:`verify_cells`): with ``dark`` and ``light`` the mean values of the cells the expected
code has black (the border's 4 (c - 1) cells included) and white,

* the *contrast* ``light - dark`` must be at least :data:`MIN_CONTRAST` grey levels (a flat or dark patch,
  a quad off the marker, is refused however its cells fall), and
* at most :data:`MAX_DISAGREE` cells may lie on the wrong side of the midpoint ``(dark + light) / 2``.

Why it does not accept a wrong id: a family keeps any two codes, and any code and its own rotations, a
minimum number of cells apart, ``d`` (:func:`min_distance`, computed from the family's codes: tag36h11 11,
tag16h5 5, DICT_4X4_50 4, DICT_4X4_1000 2, DICT_ARUCO_ORIGINAL 0: some of its codes equal another's
turned), so a different marker under a correctly
placed quad (or this one turned by 90 degrees) disagrees in at least ``d`` cells. At most
:func:`allowed_disagreements` cells may disagree, ``min(MAX_DISAGREE, d - 4)``: a wrong code is then taken
only if at least 4 of its cells are misread towards the expected code. A family with ``d < 4`` is not
verified at all (every quad refused: its robots' boxes are decoded). A quad shifted by half a cell reads the
border half on the white quiet zone and the code cells mixed with their neighbours. ``tests/test_tracking.py`` checks it on rendered frames, every face of 2 px a
cell or more against the whole-frame decoder's ids: measured 0 disagreeing cells under the face's own id,
>= 11 under each of the 586 other ids, >= 16 turned, >= 11 shifted by half a cell along either side.
"""

from __future__ import annotations

import functools

import numpy as np

from fidtrack.markers.families import get_family
from fidtrack.vision.errors import GeometryError

#: minimum contrast (grey levels, 8-bit) between the expected white and black cells' means: a flat or dark
#: patch is refused however its cells fall. The rendered faces of the ``standard`` run show 145-214
#: (``CAMERA_LIKE``; 94 for the smallest, foreshortened ones).
MIN_CONTRAST = 30.0
#: at most this many cells (of ``c^2``, border included) on the wrong side of the midpoint (fewer for a family
#: whose codes are close: :func:`allowed_disagreements`)
MAX_DISAGREE = 1
#: a wrong code is accepted only if at least this many of its cells are misread towards the expected one
MARGIN_CELLS = 4
#: sample offsets inside a cell (cell units, from its centre), 2 x 2
_SUB = np.array([[-0.25, -0.25], [0.25, -0.25], [-0.25, 0.25], [0.25, 0.25]])


@functools.lru_cache(maxsize=4096)
def expected_cells(family: str, marker_id: int) -> np.ndarray:
    """(c, c) bool: True where the code of ``marker_id`` is white, black border included, row 0 the top
    (corner TL to TR), from the family's own code image (:meth:`fidtrack.markers.families.MarkerFamily.code_image`)."""
    out = np.asarray(get_family(family).code_image(int(marker_id), 1)) > 127
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=32)
def min_distance(family: str) -> int:
    """The least number of cells in which two codes of ``family`` differ, a code's own rotations by 90, 180 and
    270 degrees counted as other codes (what a quad read with its corners turned would show)."""
    fam = get_family(family)
    codes = np.stack([expected_cells(family, m) for m in range(fam.size)])  # (N, c, c)
    rots = np.stack([np.rot90(codes, k, axes=(1, 2)) for k in range(4)], 1)  # (N, 4, c, c)
    flat = codes.reshape(len(codes), -1)
    allr = rots.reshape(len(codes) * 4, -1)
    best = flat.shape[1]
    for lo in range(0, len(flat), 64):  # chunks keep the (64, 4N, c^2) comparison small
        d = np.count_nonzero(flat[lo:lo + 64, None, :] != allr[None, :, :], axis=2)  # (n, 4N)
        own = np.arange(lo, min(lo + 64, len(flat)))
        d[np.arange(len(own)), own * 4] = flat.shape[1]  # a code against itself, unturned
        best = min(best, int(d.min()))
    return best


def allowed_disagreements(family: str) -> int:
    """Cells that may disagree for ``family`` (module text): ``min(MAX_DISAGREE, d - MARGIN_CELLS)``; negative:
    the family is not verified."""
    return min(MAX_DISAGREE, min_distance(family) - MARGIN_CELLS)


@functools.lru_cache(maxsize=16)
def _grid(cells: int) -> tuple[np.ndarray, np.ndarray]:
    """(u, v): the sample points in the unit square, (c * c * 4,) each, cell-major (row i, column j, sample)."""
    i, j = np.mgrid[0:cells, 0:cells]
    centres = np.stack([j.ravel() + 0.5, i.ravel() + 0.5], -1)  # (c^2, 2): x = column, y = row
    pts = (centres[:, None, :] + _SUB[None]).reshape(-1, 2) / cells
    return pts[:, 0].copy(), pts[:, 1].copy()


def square_to_quads(quads: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The points ``(u, v)`` of the unit square mapped into each quad by the homography taking the square's
    corners (0, 0), (1, 0), (1, 1), (0, 1) to the quad's corners 0..3 (Heckbert, *Fundamentals of Texture
    Mapping and Image Warping*, 1989, sec. 2.2.3: the square-to-quadrilateral projective map in closed form).

    Parameters
    ----------
    quads : (M, 4, 2) array
    u, v : (N,) arrays

    Returns
    -------
    (M, N, 2) array.
    """
    x, y = quads[:, :, 0], quads[:, :, 1]
    dx1, dx2, dx3 = x[:, 1] - x[:, 2], x[:, 3] - x[:, 2], x[:, 0] - x[:, 1] + x[:, 2] - x[:, 3]
    dy1, dy2, dy3 = y[:, 1] - y[:, 2], y[:, 3] - y[:, 2], y[:, 0] - y[:, 1] + y[:, 2] - y[:, 3]
    den = dx1 * dy2 - dx2 * dy1
    with np.errstate(divide="ignore", invalid="ignore"):
        g = (dx3 * dy2 - dx2 * dy3) / den
        h = (dx1 * dy3 - dx3 * dy1) / den
    a, b = x[:, 1] - x[:, 0] + g * x[:, 1], x[:, 3] - x[:, 0] + h * x[:, 3]
    d, e = y[:, 1] - y[:, 0] + g * y[:, 1], y[:, 3] - y[:, 0] + h * y[:, 3]
    w = g[:, None] * u + h[:, None] * v + 1.0
    return np.stack([(a[:, None] * u + b[:, None] * v + x[:, :1]) / w,
                     (d[:, None] * u + e[:, None] * v + y[:, :1]) / w], -1)


def read_cells(gray: np.ndarray, quads, cells: int) -> np.ndarray:
    """Mean grey value of every code cell of each quad.

    Parameters
    ----------
    gray : (H, W) array
        Grey image.
    quads : (M, 4, 2) array
        Corners TL, TR, BR, BL of the black square (OpenCV pixels).
    cells : int
        Cells across the code, border included.

    Returns
    -------
    (M, cells, cells) float64, grey levels; row 0 is the top of the code. NaN for a degenerate quad.
    """
    import cv2

    q = np.asarray(quads, np.float64).reshape(-1, 4, 2)
    if len(q) == 0:
        return np.zeros((0, cells, cells))
    pts = square_to_quads(q, *_grid(cells)).reshape(1, -1, 2).astype(np.float32)
    img = gray if gray.dtype in (np.uint8, np.float32) else np.asarray(gray, np.float32)
    val = cv2.remap(img, pts[..., 0], pts[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    val = val.astype(np.float64).reshape(len(q), cells, cells, len(_SUB)).mean(-1)
    val[~np.all(np.isfinite(pts.reshape(len(q), -1, 2)), axis=(1, 2))] = np.nan
    return val


def verify_cells(values: np.ndarray, expected: np.ndarray, min_contrast: float = MIN_CONTRAST,
                 max_disagree: int = MAX_DISAGREE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The test of the module text, for one quad or many.

    Parameters
    ----------
    values : (..., c, c) array
        Cell values (:func:`read_cells`).
    expected : (..., c, c) bool array
        True where the code is white (:func:`expected_cells`).

    Returns
    -------
    accepted (...,) bool, disagreeing cells (...,) int, contrast (...,) float (grey levels; NaN: not read).
    """
    v = np.asarray(values, float)
    E = np.broadcast_to(np.asarray(expected, bool), v.shape)
    n_light = E.sum((-2, -1))
    light = np.where(E, v, 0.0).sum((-2, -1)) / n_light
    dark = np.where(E, 0.0, v).sum((-2, -1)) / (v.shape[-1] * v.shape[-2] - n_light)
    contrast = light - dark
    bad = np.count_nonzero((v > 0.5 * (light + dark)[..., None, None]) != E, axis=(-2, -1))
    ok = (contrast >= min_contrast) & (bad <= max_disagree)  # NaN contrast: False
    return ok, bad, contrast


def verify_quads(gray: np.ndarray, quads, marker_ids, family: str, min_contrast: float = MIN_CONTRAST,
                 max_disagree: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`read_cells` and :func:`verify_cells` in one compiled pass (numba; the same arithmetic without
    their per-call numpy overhead, which is most of their cost on a few quads): is the code of
    ``marker_ids[k]`` inside ``quads[k]``?

    Parameters
    ----------
    gray : (H, W) array
        Grey image (uint8, uint16 or float).
    quads : (M, 4, 2) array
        Refined corners TL, TR, BR, BL (OpenCV pixels).
    marker_ids : sequence of M ints
    family : str
    max_disagree : int, optional
        Cells that may disagree; default :func:`allowed_disagreements` of the family.

    Returns
    -------
    accepted (M,) bool, disagreeing cells (M,) int, contrast (M,) float (grey levels; NaN: a degenerate quad).
    """
    q = np.ascontiguousarray(np.asarray(quads, np.float64).reshape(-1, 4, 2))
    cells = get_family(family).cells
    M = len(q)
    ids = list(marker_ids)
    if len(ids) != M:
        raise GeometryError(f"verify_quads: {M} quads but {len(ids)} marker ids")
    if not np.all(np.isfinite(q)):
        raise GeometryError("verify_quads: quad corners must be finite")
    img = np.asarray(gray)
    if img.ndim != 2 or img.size == 0:
        raise GeometryError(f"verification needs a grey (H, W) image, got shape {img.shape}")
    k = allowed_disagreements(family) if max_disagree is None else int(max_disagree)
    bad, contrast = np.zeros(M, np.int64), np.full(M, np.nan)
    if M and k >= 0:
        if img.dtype not in (np.uint8, np.uint16, np.float32, np.float64) or not img.flags.c_contiguous:
            img = np.ascontiguousarray(img, np.float32)
        E = np.ascontiguousarray(np.stack([expected_cells(family, int(m)) for m in ids]))
        from fidtrack.vision.detect.verify_kernel import verify_kernel

        verify_kernel(img, q, E, _SUB, np.empty((cells, cells)), bad, contrast)
    return (contrast >= min_contrast) & (bad <= k), bad, contrast

