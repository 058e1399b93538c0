"""Marker families by name: every OpenCV ArUco dictionary and the AprilTag families.

Names are canonicalised: AprilTag families are spelled ``tag36h11`` (also
accepted: ``DICT_APRILTAG_36h11``, ``apriltag_36h11``, any case); ArUco
dictionaries are spelled ``DICT_4X4_50`` (also accepted: ``4x4_50``,
``aruco_4x4_50``; the original ArUco dictionary is ``DICT_ARUCO_ORIGINAL``).

A code image is the square bounded by the black border: ``cells`` = marker bits
+ 2 border cells on a side. Its side in metres is the *code size* (AprilTag's
"tag size"); the white quiet zone around it belongs to the face, not the code.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass

import numpy as np

from fidtrack.vision.errors import FamilyError

#: AprilTag families that OpenCV carries a code table for (renderable, decodable by both backends)
APRILTAG_FAMILIES = ("tag16h5", "tag25h9", "tag36h10", "tag36h11")
#: AprilTag 3 families with a non-classic layout; named so the error can say why they are refused
_APRILTAG3_ONLY = ("tagCircle21h7", "tagCircle49h12", "tagStandard41h12", "tagStandard52h13", "tagCustom48h12")


def _aruco_names() -> tuple[str, ...]:
    import cv2

    names = [n for n in dir(cv2.aruco) if n.startswith("DICT_") and "APRILTAG" not in n]
    # OpenCV exposes both DICT_ARUCO_MIP_36h12 and DICT_ARUCO_MIP_36H12: keep the documented one
    seen, out = set(), []
    for n in sorted(names, key=lambda n: (n.upper(), n == n.upper())):
        key = n.upper()
        if key not in seen:
            seen.add(key)
            out.append(n)
    return tuple(out)


def available_families() -> tuple[str, ...]:
    """Canonical names of every supported family."""
    return APRILTAG_FAMILIES + _aruco_names()


def canonical_name(name: str) -> str:
    """Canonical spelling of a family name; :class:`FamilyError` if unknown.

    >>> canonical_name("DICT_APRILTAG_36h11")
    'tag36h11'
    >>> canonical_name("4x4_50")
    'DICT_4X4_50'
    """
    if not isinstance(name, str) or not name.strip():
        raise FamilyError(f"marker family must be a non-empty name, got {name!r}")
    raw = name.strip()
    low = raw.lower()
    m = re.fullmatch(r"(?:dict_)?(?:apriltag_?|tag)(\d+h\d+)", low)
    if m:
        cand = "tag" + m.group(1)
        if cand in APRILTAG_FAMILIES:
            return cand
    for fam in _APRILTAG3_ONLY:
        if low == fam.lower():
            raise FamilyError(
                f"marker family {fam!r} has no classic square layout that OpenCV can render or decode; "
                f"use one of {', '.join(APRILTAG_FAMILIES)} or an ArUco dictionary"
            )
    aruco = {n.upper(): n for n in _aruco_names()}
    key = low.upper()
    for cand in (key, "DICT_" + key, "DICT_" + key.removeprefix("ARUCO_")):
        if cand in aruco:
            return aruco[cand]
    raise FamilyError(
        f"unknown marker family {name!r}; known: {', '.join(available_families())}"
    )


@dataclass(frozen=True)
class MarkerFamily:
    """One marker family.

    Attributes
    ----------
    name : str
        Canonical name (``tag36h11``, ``DICT_4X4_50``).
    opencv_name : str
        Name of the matching ``cv2.aruco`` predefined dictionary.
    bits : int
        Data bits on a side (6 for tag36h11).
    size : int
        Number of ids (0 ... size - 1).
    max_correction_bits : int
        Bit errors OpenCV's decoder may correct for this dictionary.
    """

    name: str
    opencv_name: str
    bits: int
    size: int
    max_correction_bits: int

    @property
    def is_apriltag(self) -> bool:
        return self.name.startswith("tag")

    @property
    def cells(self) -> int:
        """Cells across the code's black square (bits + 2 border cells)."""
        return self.bits + 2

    def opencv_dictionary(self):
        """The ``cv2.aruco.Dictionary`` of this family."""
        import cv2

        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.opencv_name))

    def check_id(self, marker_id: int) -> int:
        if not (0 <= int(marker_id) < self.size):
            raise FamilyError(f"marker id {marker_id} is outside {self.name}'s range 0..{self.size - 1}")
        return int(marker_id)

    def code_image(self, marker_id: int, px_per_cell: int = 1) -> np.ndarray:
        """The code as a uint8 image, black border included, ``cells * px_per_cell`` square.

        Row 0 is the top of the code as printed (the edge from corner TL to TR
        of the face's documented corner order).
        """
        return _code_image(self.name, self.check_id(marker_id), int(px_per_cell))


@functools.lru_cache(maxsize=4096)
def _code_image(name: str, marker_id: int, px_per_cell: int) -> np.ndarray:
    import cv2

    fam = get_family(name)
    img = cv2.aruco.generateImageMarker(
        fam.opencv_dictionary(), marker_id, fam.cells * px_per_cell, borderBits=1
    )
    img.setflags(write=False)
    return img


@functools.lru_cache(maxsize=None)
def get_family(name: str) -> MarkerFamily:
    """The :class:`MarkerFamily` for any accepted spelling of its name."""
    import cv2

    canon = canonical_name(name)
    opencv_name = "DICT_APRILTAG_" + canon[3:] if canon.startswith("tag") else canon
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, opencv_name))
    return MarkerFamily(
        name=canon,
        opencv_name=opencv_name,
        bits=int(d.markerSize),
        size=int(d.bytesList.shape[0]),
        max_correction_bits=int(d.maxCorrectionBits),
    )
