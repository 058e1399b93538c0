"""The structure registry: which marker ids belong to which robot and face.

Several structures (of one marker family) can be registered at once, e.g. a
fleet where two robot types carry different prisms; their id ranges must not
overlap.
"""

from __future__ import annotations

from dataclasses import dataclass

from fidtrack.vision.errors import SpecError
from .structure import FaceId, StructureSpec


@dataclass(frozen=True)
class FaceRef:
    """A registered face: the robot, its face index and the structure it is on."""

    robot_id: int
    face_index: int
    spec: StructureSpec


class Registry:
    """Marker id -> (robot, face, structure), for one marker family."""

    def __init__(self, specs):
        specs = [specs] if isinstance(specs, StructureSpec) else list(specs)
        if not specs:
            raise SpecError("a registry needs at least one structure")
        fams = {s.family for s in specs}
        if len(fams) != 1:
            raise SpecError(f"registered structures use different marker families {sorted(fams)}; use one")
        self.specs = tuple(specs)
        self.family = specs[0].family
        self._by_robot: dict[int, StructureSpec] = {}
        for s in specs:
            for r in s.robot_ids:
                if r in self._by_robot:
                    raise SpecError(f"robot {r} is registered twice")
                self._by_robot[r] = s
        seen: dict[int, int] = {}
        for r, s in self._by_robot.items():
            for mid in s.marker_ids(r):
                if mid in seen:
                    raise SpecError(f"marker id {mid} names both robot {seen[mid]} and robot {r}")
                seen[mid] = r

    def lookup(self, marker_id: int) -> FaceRef | None:
        """The face an id names, or ``None`` for an id no registered robot carries."""
        for s in self.specs:
            f: FaceId | None = s.lookup(marker_id)
            if f is not None and self._by_robot.get(f.robot_id) is s:
                return FaceRef(f.robot_id, f.face_index, s)
        return None

    def spec_of(self, robot_id: int) -> StructureSpec:
        try:
            return self._by_robot[robot_id]
        except KeyError:
            raise SpecError(f"robot {robot_id} is not registered") from None

    @property
    def robot_ids(self) -> tuple[int, ...]:
        return tuple(sorted(self._by_robot))
