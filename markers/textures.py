"""Face textures: the image a face carries, code plus white quiet zone."""

from __future__ import annotations

import numpy as np

from fidtrack.vision.errors import SpecError
from .structure import StructureSpec


def face_texture(spec: StructureSpec, robot_id: int, face_index: int, px_per_m: float = 4000.0) -> np.ndarray:
    """Greyscale uint8 image of one whole face panel (white, code centred).

    Parameters
    ----------
    px_per_m : float
        Resolution; the code's cells are drawn with nearest-neighbour edges.

    Returns
    -------
    (H, W) uint8 with ``W = round(face_width * px_per_m)``.
    """
    if not px_per_m > 0:
        raise SpecError(f"px_per_m must be positive, got {px_per_m}")
    fam = spec.marker_family
    code = fam.code_image(spec.marker_id(robot_id, face_index), 1)
    W = int(round(spec.face_width * px_per_m))
    H = int(round(spec.face_height * px_per_m))
    img = np.full((H, W), 255, np.uint8)
    # pixel centres of the panel, in metres from its top-left corner
    xs = (np.arange(W) + 0.5) / px_per_m - (spec.face_width - spec.code_size) / 2
    ys = (np.arange(H) + 0.5) / px_per_m - (spec.face_height - spec.code_size) / 2
    cx = np.floor(xs / spec.code_size * fam.cells).astype(int)
    cy = np.floor(ys / spec.code_size * fam.cells).astype(int)
    inx = (cx >= 0) & (cx < fam.cells)
    iny = (cy >= 0) & (cy < fam.cells)
    sub = code[np.ix_(cy[iny], cx[inx])]
    img[np.ix_(np.flatnonzero(iny), np.flatnonzero(inx))] = sub
    return img
