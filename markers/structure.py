"""Marker structures: an n-gon prism on a robot's back with some faces populated.

Geometry, in the robot body frame B (REP-103: x forward, y left, z up, origin
on the ground under the robot's centre):

* Polygon side ``k`` (``k = 0 ... sides - 1``) has its outward normal at the
  angle ``phi_k = 2 pi k / sides`` from the forward axis, counter-clockwise
  about z. The default truncated octagon populates ``k = 2 ... 6``: normals at
  90, 135, 180, 225 and 270 degrees (the back half).
* ``face_index`` numbers the *populated* sides in the order they are listed
  (0 ... faces_per_robot - 1). Marker ids: ``id = robot_id * faces_per_robot
  + face_index``.
* **Corner order** (fixed; the detector returns corners in the same order):
  the four corners of the code's black square as seen from outside the face,
  upright (z up): ``TL, TR, BR, BL`` (top-left, top-right, bottom-right,
  bottom-left). This is OpenCV ArUco's order for a marker seen upright.

A spec is a small YAML or JSON file; ``assets/structures/`` holds the default.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from fidtrack.vision.errors import SpecError
from .families import MarkerFamily, get_family

#: Names of the corners, in the documented order.
CORNER_ORDER = ("TL", "TR", "BR", "BL")


@dataclass(frozen=True)
class FaceId:
    """What a marker id names: a robot and one face of its structure."""

    robot_id: int
    face_index: int


@dataclass(frozen=True)
class StructureSpec:
    """An n-gon prism marker structure.

    Attributes
    ----------
    sides : int
        Polygon sides (8 for the octagon).
    faces : tuple of int
        Populated polygon sides, in face-index order.
    face_width, face_height : float
        Face (panel) size in metres; ``face_width`` is the polygon's side length.
    code_size : float
        Side of the code's black square in metres (AprilTag's tag size).
    center_height : float
        Height of the face centres above the ground, metres.
    family : str
        Marker family name (any accepted spelling; stored canonical).
    robot_ids : tuple of int
        Registered robots.
    min_margin_cells : float
        Smallest white quiet zone around the code, in code cells, that the
        spec accepts.
    name : str
        Free-form name.
    """

    sides: int = 8
    faces: tuple[int, ...] = (2, 3, 4, 5, 6)
    face_width: float = 0.10
    face_height: float = 0.10
    code_size: float = 0.08
    center_height: float = 0.20
    family: str = "tag36h11"
    robot_ids: tuple[int, ...] = (0, 1, 2, 3)
    min_margin_cells: float = 1.0
    name: str = "truncated_octagon"

    # ---- construction -------------------------------------------------
    def __post_init__(self):
        object.__setattr__(self, "faces", tuple(int(f) for f in self.faces))
        object.__setattr__(self, "robot_ids", tuple(int(r) for r in self.robot_ids))
        fam = get_family(self.family)
        object.__setattr__(self, "family", fam.name)
        self._validate(fam)

    def _validate(self, fam: MarkerFamily) -> None:
        if not (isinstance(self.sides, int) and self.sides >= 3):
            raise SpecError(f"sides must be an integer >= 3, got {self.sides!r}")
        if not self.faces:
            raise SpecError("a structure needs at least one populated face")
        if len(set(self.faces)) != len(self.faces):
            raise SpecError(f"faces lists a side twice: {list(self.faces)}")
        bad = [f for f in self.faces if not 0 <= f < self.sides]
        if bad:
            raise SpecError(f"faces {bad} are not sides of a {self.sides}-gon (0..{self.sides - 1})")
        for key in ("face_width", "face_height", "code_size", "center_height"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise SpecError(f"{key} must be a positive length in metres, got {v!r}")
        cell = self.code_size / fam.cells
        margin = min(self.face_width, self.face_height) - self.code_size
        if margin / 2 < self.min_margin_cells * cell - 1e-12:
            raise SpecError(
                f"code_size {self.code_size} m leaves a quiet zone of {margin / 2:.4f} m on a "
                f"{self.face_width} x {self.face_height} m face; {fam.name} needs at least "
                f"{self.min_margin_cells} cell(s) = {self.min_margin_cells * cell:.4f} m"
            )
        if self.center_height - self.face_height / 2 < 0:
            raise SpecError("faces would reach below the ground: center_height < face_height / 2")
        if not self.robot_ids:
            raise SpecError("robot_ids is empty")
        if len(set(self.robot_ids)) != len(self.robot_ids) or min(self.robot_ids) < 0:
            raise SpecError(f"robot_ids must be distinct non-negative integers, got {list(self.robot_ids)}")
        top = max(self.robot_ids) * self.faces_per_robot + self.faces_per_robot - 1
        if top >= fam.size:
            raise SpecError(
                f"robot {max(self.robot_ids)} needs marker id {top}, but {fam.name} has only {fam.size} ids"
            )

    @classmethod
    def from_dict(cls, d: dict) -> "StructureSpec":
        if not isinstance(d, dict):
            raise SpecError(f"a structure spec must be a mapping, got {type(d).__name__}")
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(d) - known)
        if unknown:
            raise SpecError(f"unknown structure spec keys: {unknown}; known: {sorted(known)}")
        try:
            return cls(**d)
        except TypeError as e:  # wrong value types deep inside
            raise SpecError(f"bad structure spec: {e}") from None

    @classmethod
    def load(cls, path: str | Path) -> "StructureSpec":
        """Read a spec from a ``.yaml``/``.yml`` or ``.json`` file."""
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as e:
            raise SpecError(f"cannot read structure spec {path}: {e.strerror or e}") from None
        try:
            if path.suffix.lower() == ".json":
                d = json.loads(text)
            else:
                import yaml

                d = yaml.safe_load(text)
        except Exception as e:  # yaml.YAMLError, json.JSONDecodeError
            raise SpecError(f"structure spec {path} is not valid {path.suffix[1:] or 'YAML'}: {e}") from None
        return cls.from_dict(d)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["faces"] = list(self.faces)
        d["robot_ids"] = list(self.robot_ids)
        return d

    def save(self, path: str | Path) -> None:
        path = Path(path)
        if path.suffix.lower() == ".json":
            path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        else:
            import yaml

            path.write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))

    def with_(self, **changes) -> "StructureSpec":
        return replace(self, **changes)

    # ---- ids -------------------------------------------------------------
    @property
    def marker_family(self) -> MarkerFamily:
        return get_family(self.family)

    @property
    def faces_per_robot(self) -> int:
        return len(self.faces)

    def marker_id(self, robot_id: int, face_index: int) -> int:
        """``id = robot_id * faces_per_robot + face_index``."""
        if robot_id not in self.robot_ids:
            raise SpecError(f"robot {robot_id} is not registered (robot_ids {list(self.robot_ids)})")
        if not 0 <= face_index < self.faces_per_robot:
            raise SpecError(f"face_index {face_index} out of range 0..{self.faces_per_robot - 1}")
        return robot_id * self.faces_per_robot + face_index

    def lookup(self, marker_id: int) -> FaceId | None:
        """(robot, face) of a marker id, or ``None`` for an id no registered robot has."""
        marker_id = int(marker_id)
        if marker_id < 0:
            return None
        robot, face = divmod(marker_id, self.faces_per_robot)
        if robot not in self.robot_ids:
            return None
        return FaceId(robot, face)

    def marker_ids(self, robot_id: int) -> list[int]:
        return [self.marker_id(robot_id, f) for f in range(self.faces_per_robot)]

    def unregistered_ids(self, count: int, start_robot: int | None = None) -> list[int]:
        """``count`` valid ids of the family that belong to no registered robot (distractors)."""
        fam = self.marker_family
        out = []
        for mid in range(fam.size):
            if self.lookup(mid) is None and (start_robot is None or mid >= start_robot * self.faces_per_robot):
                out.append(mid)
                if len(out) == count:
                    break
        return out

    # ---- geometry ------------------------------------------------------
    @property
    def apothem(self) -> float:
        """Distance from the prism axis to each face, metres."""
        return self.face_width / (2 * math.tan(math.pi / self.sides))

    def side_angle(self, side: int) -> float:
        """Outward normal angle of polygon side ``side``, radians from the forward axis."""
        return 2 * math.pi * side / self.sides

    def face_angle(self, face_index: int) -> float:
        return self.side_angle(self.faces[face_index])

    def face_frame(self, face_index: int) -> np.ndarray:
        """``T_B_F`` (4x4): face frame F at the face centre, x to the right as seen from
        outside, y down, z into the face (an OpenCV-camera-like frame looking at the face
        from outside would see x right, y down). Corner (u, v) of a code of side s in F is
        (+-s/2, +-s/2, 0)."""
        phi = self.face_angle(face_index)
        n = np.array([math.cos(phi), math.sin(phi), 0.0])
        up = np.array([0.0, 0.0, 1.0])
        right = np.cross(up, n)  # as seen from outside: observer looks along -n with z up
        T = np.eye(4)
        T[:3, 0] = right
        T[:3, 1] = -up
        T[:3, 2] = -n
        T[:3, 3] = self.apothem * n + np.array([0.0, 0.0, self.center_height])
        return T

    def _square(self, face_index: int, w: float, h: float) -> np.ndarray:
        # cached (a spec is frozen): the per-frame pipeline asks for the same corners several times a frame,
        # and building them costs ~0.1 ms (np.cross and friends), a copy 1 us
        return _square_of(self, face_index, w, h).copy()

    def _square_uncached(self, face_index: int, w: float, h: float) -> np.ndarray:
        T = self.face_frame(face_index)
        local = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])  # TL TR BR BL
        return local[:, :1] * T[:3, 0] + local[:, 1:] * T[:3, 1] + T[:3, 3]

    def code_corners(self, face_index: int) -> np.ndarray:
        """(4, 3) corners of the code's black square in B, order TL, TR, BR, BL."""
        return self._square(face_index, self.code_size, self.code_size)

    def face_corners(self, face_index: int) -> np.ndarray:
        """(4, 3) corners of the whole face panel in B, order TL, TR, BR, BL."""
        return self._square(face_index, self.face_width, self.face_height)

    def all_code_corners(self) -> np.ndarray:
        """(faces_per_robot, 4, 3) code corners of every face, face-index order."""
        return np.stack([self.code_corners(f) for f in range(self.faces_per_robot)])

    def face_normal(self, face_index: int) -> np.ndarray:
        phi = self.face_angle(face_index)
        return np.array([math.cos(phi), math.sin(phi), 0.0])

    def neighbours(self, face_a: int, face_b: int) -> bool:
        """True when two populated faces share an edge of the polygon."""
        a, b = self.faces[face_a], self.faces[face_b]
        return (a - b) % self.sides in (1, self.sides - 1)


def load_structure(spec: str | Path | StructureSpec | None = None) -> StructureSpec:
    """A :class:`StructureSpec` from a path, a spec, or ``None`` for the default in ``assets/``."""
    if isinstance(spec, StructureSpec):
        return spec
    if spec is None:
        from fidtrack.assets import DEFAULT_STRUCTURE

        spec = DEFAULT_STRUCTURE
    return StructureSpec.load(spec)


@functools.lru_cache(maxsize=1024)
def _square_of(spec: StructureSpec, face_index: int, w: float, h: float) -> np.ndarray:
    return spec._square_uncached(face_index, w, h)
