import json
import math

import numpy as np
import pytest

from fidtrack.vision.errors import SpecError
from fidtrack.markers.structure import FaceId, StructureSpec, load_structure


def test_default_spec_from_assets(spec):
    assert spec.sides == 8 and spec.faces == (2, 3, 4, 5, 6) and spec.faces_per_robot == 5
    assert spec.face_width == 0.10 and spec.center_height == 0.20
    angles = [math.degrees(spec.face_angle(f)) for f in range(5)]
    np.testing.assert_allclose(angles, [90, 135, 180, 225, 270])


def test_id_map_both_ways(spec):
    for r in spec.robot_ids:
        for f in range(spec.faces_per_robot):
            mid = spec.marker_id(r, f)
            assert mid == r * 5 + f
            assert spec.lookup(mid) == FaceId(r, f)
    assert spec.lookup(max(spec.robot_ids) * 5 + 5) is None  # next robot is not registered
    assert spec.lookup(-1) is None
    for mid in spec.unregistered_ids(10):
        assert spec.lookup(mid) is None


def test_corner_order_and_geometry(spec):
    """TL, TR, BR, BL as seen from outside, upright: the rear face (normal -x) seen from behind."""
    rear = 2  # side 4, normal at 180 deg
    c = spec.code_corners(rear)
    s = spec.code_size / 2
    # seen from behind the robot (looking along +x), right is -y and up is +z
    np.testing.assert_allclose(c[:, 0], -spec.apothem)
    np.testing.assert_allclose(c[:, 1], [s, -s, -s, s])
    np.testing.assert_allclose(c[:, 2], 0.20 + np.array([s, s, -s, -s]))
    for f in range(spec.faces_per_robot):
        c = spec.code_corners(f)
        n = spec.face_normal(f)
        # counter-clockwise about the outward normal when seen from outside means TL->TR->BR is clockwise
        assert np.dot(np.cross(c[1] - c[0], c[2] - c[1]), n) < 0
        np.testing.assert_allclose(np.linalg.norm(c[1] - c[0]), spec.code_size)
        np.testing.assert_allclose((c - c.mean(0)) @ n, 0, atol=1e-15)
        np.testing.assert_allclose(c.mean(0) @ n, spec.apothem)
    assert spec.all_code_corners().shape == (5, 4, 3)


def test_neighbours(spec):
    assert spec.neighbours(0, 1) and spec.neighbours(3, 4) and not spec.neighbours(0, 2)
    assert not spec.neighbours(0, 4)  # sides 2 and 6 are not adjacent on the octagon


@pytest.mark.parametrize("change, match", [
    (dict(sides=2), "sides"), (dict(faces=()), "at least one"), (dict(faces=(2, 2)), "twice"),
    (dict(faces=(9,)), "not sides"), (dict(face_width=-0.1), "positive"), (dict(code_size=0.099), "quiet zone"),
    (dict(center_height=0.01), "below the ground"), (dict(robot_ids=()), "empty"), (dict(robot_ids=(1, 1)), "distinct"),
    (dict(family="DICT_4X4_50", code_size=0.07, robot_ids=(0, 10)), "only 50 ids"), (dict(family="nope"), "unknown marker family"),
])
def test_invalid_specs(spec, change, match):
    d = spec.to_dict()
    d.update(change)
    with pytest.raises(SpecError, match=match):
        StructureSpec.from_dict(d)


def test_unknown_keys_and_files(tmp_path):
    with pytest.raises(SpecError, match="unknown structure spec keys"):
        StructureSpec.from_dict({"sides": 8, "colour": "red"})
    with pytest.raises(SpecError, match="cannot read"):
        StructureSpec.load(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("sides: [8\n")
    with pytest.raises(SpecError, match="not valid"):
        StructureSpec.load(bad)
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(SpecError, match="mapping"):
        StructureSpec.load(bad)


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_save_load_round_trip(tmp_path, spec, suffix):
    hexa = spec.with_(sides=6, faces=(2, 3, 4), family="DICT_APRILTAG_25h9", code_size=0.07,
                     robot_ids=(0, 1, 2), name="hexa")
    p = tmp_path / f"hexa{suffix}"
    hexa.save(p)
    back = load_structure(p)
    assert back == hexa and back.family == "tag25h9"
    if suffix == ".json":
        assert json.loads(p.read_text())["faces"] == [2, 3, 4]


def test_face_texture(spec):
    from fidtrack.markers.textures import face_texture

    img = face_texture(spec, 1, 2, px_per_m=1000)
    assert img.shape == (100, 100)
    assert np.all(img[:10] == 255) and np.all(img[:, :10] == 255)  # quiet zone
    assert np.all(img[10:20, 10:90] == 0)  # top border row of cells
    code = spec.marker_family.code_image(spec.marker_id(1, 2), 10)
    np.testing.assert_array_equal(img[10:90, 10:90], code)
