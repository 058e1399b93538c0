"""Grouping: decoded faces -> robots, with consistency checks.

For each registered robot seen in an image:

1. **Duplicates**: the same marker id twice (two robots with one id, or a
   printing mistake): the better-quality one is kept, the other flagged.
2. **Geometry**: a convex n-gon prism shows at most ``ceil(n / 2)`` faces at
   once; faces beyond that (lowest quality first) are flagged.
3. **Pose agreement** (with a camera model): each face's single-face pose
   (both IPPE candidates) gives ``T_cam_robot``; a face whose candidates all
   disagree with the consensus of its robot's other faces (rotation over
   ``max_angle_deg`` or position over ``max_offset`` of the range) is flagged.
4. **Adjacency** (without a camera model): the faces kept must be neighbours
   on the structure, a contiguous run of sides; faces off the best run are
   flagged.

Flagged faces stay in the output with their reason; the robot's pose uses only
``faces``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fidtrack.markers.registry import Registry
from fidtrack.markers.structure import StructureSpec
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.detect.detector import FaceDetection
from fidtrack.vision.detect.ippe import planar_pose_candidates
from fidtrack.vision.errors import GeometryError
from fidtrack.vision.geometry.so3 import rotation_angle


@dataclass
class RobotObservation:
    """One robot in one image: the faces to use, and the faces left out with why."""

    robot_id: int
    spec: StructureSpec
    faces: list[FaceDetection]
    flagged: list[tuple[FaceDetection, str]] = field(default_factory=list)

    @property
    def face_indices(self) -> list[int]:
        return [f.face_index for f in self.faces]

    def to_dict(self) -> dict:
        return {"robot_id": self.robot_id, "faces": self.face_indices,
                "flagged": [{"face_index": f.face_index, "marker_id": f.marker_id, "reason": why}
                            for f, why in self.flagged]}


def _candidates(face: FaceDetection, spec: StructureSpec, camera: CameraModel) -> list[np.ndarray]:
    try:
        # every candidate is tried alike (_pose_outliers), so their reprojection errors are not needed
        return [c.T_cam_obj for c in planar_pose_candidates(spec.code_corners(face.face_index), face.corners, camera,
                                                            rms=False)]
    except GeometryError:
        return []


def _pose_outliers(faces, spec, camera, max_angle_deg, max_offset) -> dict[int, str]:
    cands = [_candidates(f, spec, camera) for f in faces]

    def agree(Ta, Tb) -> bool:
        rng = max(np.linalg.norm(Ta[:3, 3]), np.linalg.norm(Tb[:3, 3]), 1e-6)
        return (math.degrees(rotation_angle(Ta[:3, :3], Tb[:3, :3])) <= max_angle_deg
                and np.linalg.norm(Ta[:3, 3] - Tb[:3, 3]) <= max_offset * rng)

    # support of face i: how many other faces have a candidate agreeing with one of i's
    support = []
    for i, ci in enumerate(cands):
        s = sum(1 for j, cj in enumerate(cands) if j != i and any(agree(a, b) for a in ci for b in cj))
        support.append(s)
    best = max(support) if support else 0
    bad = {}
    if best == 0:
        if len(faces) == 2:  # two faces that disagree: keep the better one
            worse = min(range(2), key=lambda k: faces[k].decode_score)
            bad[worse] = "single-face pose disagrees with the robot's other face"
        elif len(faces) > 2:
            for i in range(len(faces)):
                bad[i] = "single-face pose disagrees with every other face"
        return bad
    for i, s in enumerate(support):
        if s < best and s < (len(faces) - 1) / 2:
            bad[i] = "single-face pose disagrees with the robot's other faces"
        if not cands[i]:
            bad[i] = "single-face pose could not be solved"
    return bad


def _adjacency_outliers(faces, spec) -> dict[int, str]:
    """Faces off the best contiguous run of sides (by total quality)."""
    sides = {f.face_index: k for k, f in enumerate(faces)}
    runs, seen = [], set()
    for fi in sorted(sides):
        if fi in seen:
            continue
        run = [fi]
        seen.add(fi)
        grow = True
        while grow:
            grow = False
            for fj in sorted(sides):
                if fj not in seen and any(spec.neighbours(fj, r) for r in run):
                    run.append(fj)
                    seen.add(fj)
                    grow = True
        runs.append(run)
    best = max(runs, key=lambda r: (sum(faces[sides[f]].decode_score for f in r), len(r)))
    return {sides[f]: "not a neighbour of the robot's other faces" for f in sides if f not in best}


def group_faces(faces: list[FaceDetection], registry: Registry, camera: CameraModel | None = None,
                max_angle_deg: float = 25.0, max_offset: float = 0.25) -> list[RobotObservation]:
    """Group decoded faces per registered robot (unknown ids are not grouped)."""
    per_robot: dict[int, list[FaceDetection]] = {}
    for f in faces:
        if f.robot_id is not None:
            per_robot.setdefault(f.robot_id, []).append(f)
    out = []
    for rid in sorted(per_robot):
        spec = registry.spec_of(rid)
        obs = RobotObservation(rid, spec, [], [])
        by_face: dict[int, FaceDetection] = {}
        for f in sorted(per_robot[rid], key=lambda f: -f.decode_score):
            if f.face_index in by_face:
                obs.flagged.append((f, "duplicate marker id in the image"))
            else:
                by_face[f.face_index] = f
        kept = [by_face[k] for k in sorted(by_face)]
        limit = math.ceil(spec.sides / 2)
        if len(kept) > limit:
            order = sorted(kept, key=lambda f: f.decode_score, reverse=True)
            for f in order[limit:]:
                obs.flagged.append((f, f"more faces than a {spec.sides}-gon shows at once ({limit})"))
            kept = sorted(order[:limit], key=lambda f: f.face_index)
        if len(kept) >= 2:
            bad = (_pose_outliers(kept, spec, camera, max_angle_deg, max_offset) if camera is not None
                   else _adjacency_outliers(kept, spec))
            for i in sorted(bad):
                obs.flagged.append((kept[i], bad[i]))
            kept = [f for i, f in enumerate(kept) if i not in bad]
        obs.faces = kept
        out.append(obs)
    return out
