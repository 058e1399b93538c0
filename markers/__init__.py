"""What a robot carries: marker families, structure geometry, id map, textures, sheets.

Depends on nothing else of fidtrack but its exception hierarchy (:mod:`fidtrack.vision.errors`).
"""

from fidtrack.vision.errors import FamilyError, FidtrackError, SpecError, UsageError
from .families import MarkerFamily, available_families, canonical_name, get_family
from .structure import CORNER_ORDER, FaceId, StructureSpec, load_structure

__all__ = [
    "CORNER_ORDER", "FaceId", "FamilyError", "FidtrackError", "MarkerFamily", "SpecError",
    "StructureSpec", "UsageError", "available_families", "canonical_name", "get_family",
    "load_structure",
]
