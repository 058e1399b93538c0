import numpy as np
import pytest

from fidtrack.markers.registry import Registry
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.detect.detector import FaceDetection
from fidtrack.vision.detect.grouping import group_faces
from fidtrack.vision.geometry.transforms import apply_T, inv_T, planar_T


def faces_of(spec, robot_id, T_C_B, cam, face_indices, quality=1.0):
    out = []
    for f in face_indices:
        uv = cam.project(apply_T(T_C_B, spec.code_corners(f)))
        out.append(FaceDetection(spec.marker_id(robot_id, f), uv, quality, "confidence", None, "test", robot_id, f))
    return out


@pytest.fixture
def scene(spec):
    cam = CameraModel.default()
    T_C_B = inv_T(cam.T_B_C) @ planar_T(1.0, 0.05, np.radians(20))
    return cam, T_C_B


def test_consistent_faces_are_all_used(spec, scene):
    cam, T = scene
    obs = group_faces(faces_of(spec, 0, T, cam, [1, 2, 3]), Registry(spec), cam)
    assert len(obs) == 1 and obs[0].face_indices == [1, 2, 3] and not obs[0].flagged


def test_face_whose_pose_disagrees_is_flagged(spec, scene):
    """A face carrying robot 0's id but seen on another, differently turned robot is left out."""
    cam, T = scene
    other = inv_T(cam.T_B_C) @ planar_T(1.4, -0.3, np.radians(-60))
    faces = faces_of(spec, 0, T, cam, [1, 2, 3]) + faces_of(spec, 0, other, cam, [4])
    obs = group_faces(faces, Registry(spec), cam)[0]
    assert obs.face_indices == [1, 2, 3]
    assert [(f.face_index, "disagrees" in why) for f, why in obs.flagged] == [(4, True)]


def test_duplicate_id_keeps_the_better_one(spec, scene):
    cam, T = scene
    a = faces_of(spec, 0, T, cam, [2], quality=0.9)
    b = faces_of(spec, 0, T, cam, [2], quality=0.4)
    b[0] = FaceDetection(b[0].marker_id, b[0].corners + 40, 0.4, "confidence", None, "test", 0, 2)
    obs = group_faces(a + b, Registry(spec), cam)[0]
    assert obs.faces == a and obs.flagged[0][0] is b[0] and "duplicate" in obs.flagged[0][1]


def test_never_more_faces_than_the_geometry_allows(spec, scene):
    cam, T = scene
    faces = faces_of(spec, 0, T, cam, [0, 1, 2, 3, 4])
    faces = [FaceDetection(f.marker_id, f.corners, q, "confidence", None, "test", 0, f.face_index)
             for f, q in zip(faces, [0.5, 0.9, 0.8, 0.7, 0.6])]
    obs = group_faces(faces, Registry(spec))[0]
    assert len(obs.faces) <= 4
    assert any("more faces than" in why for _, why in obs.flagged)


def test_without_camera_faces_must_be_neighbours(spec, scene):
    cam, T = scene
    faces = faces_of(spec, 0, T, cam, [0, 1, 3])  # 3 is not next to 0 or 1
    obs = group_faces(faces, Registry(spec))[0]
    assert obs.face_indices == [0, 1]
    assert obs.flagged[0][0].face_index == 3 and "neighbour" in obs.flagged[0][1]


def test_unknown_ids_and_several_robots(spec, scene):
    cam, T = scene
    T2 = inv_T(cam.T_B_C) @ planar_T(1.6, 0.4, 0.0)
    unknown = FaceDetection(99, np.zeros((4, 2)), 1.0, "confidence", None, "test")
    obs = group_faces(faces_of(spec, 0, T, cam, [2]) + faces_of(spec, 3, T2, cam, [1, 2]) + [unknown],
                      Registry(spec), cam)
    assert [(o.robot_id, o.face_indices) for o in obs] == [(0, [2]), (3, [1, 2])]


@pytest.mark.parametrize("margin, conf, kept", [(40.0, 0.95, "opencv"), (120.0, 0.5, "apriltag3")])
def test_faces_of_two_backends_are_ranked_on_one_scale(spec, scene, margin, conf, kept):
    """An AprilTag 3 decision margin (grey levels, tens) against an OpenCV confidence (in [0, 1]): the
    duplicate kept is the better on the common score (margin / 127.5 against confidence), not always
    AprilTag's because its raw number is larger."""
    from fidtrack.vision.detect.backends import quality_score

    cam, T = scene
    a = faces_of(spec, 0, T, cam, [2])[0]
    at = FaceDetection(a.marker_id, a.corners, margin, "decision_margin", 0, "apriltag3", 0, 2)
    cv = FaceDetection(a.marker_id, a.corners + 40, conf, "confidence", None, "opencv", 0, 2)
    assert quality_score(margin, "decision_margin") == pytest.approx(margin / 127.5)
    obs = group_faces([at, cv], Registry(spec), cam)[0]
    assert [f.backend for f in obs.faces] == [kept]
    assert [f.backend for f, _ in obs.flagged] == [{"opencv": "apriltag3", "apriltag3": "opencv"}[kept]]


def test_scores_are_clipped_and_unknown_figures_rank_last():
    from fidtrack.vision.detect.backends import quality_score

    assert quality_score(300.0, "decision_margin") == 1.0 and quality_score(-5.0, "decision_margin") == 0.0
    assert quality_score(float("nan"), "confidence") == 0.0 and quality_score(0.7, "confidence") == 0.7
