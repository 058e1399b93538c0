"""The synthetic camera: known intrinsics proved on the image, ground truth, occlusion, effects."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from fidtrack.render.effects import Effects, apply_effects
from fidtrack.render.scenes import envelope_world, random_world
from fidtrack.render.world import Robot, World
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.detect.refine import refine_quad_edges
from fidtrack.vision.geometry.transforms import apply_T

pytestmark = pytest.mark.gl

#: the test's bounds per camera (mean, max px): about 2.5x the measured values noted in the test
BOUNDS = {"square_centred": (0.10, 0.20), "fx_ne_fy_offcentre": (0.10, 0.30), "skewed": (0.04, 0.15)}
INTRINSICS = {
    "square_centred": [[1000.0, 0, 639.5], [0, 1000.0, 479.5], [0, 0, 1]],
    "fx_ne_fy_offcentre": [[1100.0, 0, 600.3], [0, 950.0, 510.7], [0, 0, 1]],
    "skewed": [[1000.0, 35.0, 650.2], [0, 1010.0, 470.9], [0, 0, 1]],
}


def detect_ids(gray, family):
    import cv2

    det = cv2.aruco.ArucoDetector(family.opencv_dictionary(), cv2.aruco.DetectorParameters())
    corners, ids, _ = det.detectMarkers(gray)
    if ids is None:
        return {}
    return {int(i): c.reshape(4, 2).astype(float) for i, c in zip(ids.ravel(), corners)}


def gray(img):
    import cv2

    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)


@pytest.mark.parametrize("name", INTRINSICS)
def test_projected_corners_agree_with_corners_found_in_the_image(renderer, spec, name):
    """Noise-free 1280x960 renders: camera-model corners vs OpenCV-detected, edge-refined corners."""
    cam = CameraModel(K=INTRINSICS[name], width=1280, height=960)
    renderer.set_camera(cam)
    rng = np.random.default_rng(7)
    errs = []
    try:
        for k in range(8):
            world = World(robots=(Robot.at(0, 0.5 + 0.25 * k, rng.uniform(-0.1, 0.1), rng.uniform(-1.3, 1.3), spec),))
            frame = renderer.render(world)
            g = gray(frame.image)
            found = detect_ids(g, spec.marker_family)
            for m in frame.truth["markers"]:
                if m["visible"] and m["span_px"] >= 20:
                    assert m["marker_id"] in found, f"visible face {m['marker_id']} not found"
                    refined = refine_quad_edges(g, found[m["marker_id"]], cells=spec.marker_family.cells)
                    errs += list(np.linalg.norm(refined - np.asarray(m["corners"]), axis=1))
    finally:
        renderer.set_camera(CameraModel.default())
    errs = np.asarray(errs)
    assert len(errs) >= 60
    # per camera, within about 2.5x of what it measures (python bench/known_intrinsics.py prints the same frames;
    # the targets were 0.15 and 0.5 px): mean 0.039 / 0.041 / 0.016 px, max 0.078 / 0.135 / 0.057 px
    mean_max, max_max = BOUNDS[name]
    print(f"{name}: mean {errs.mean():.3f} px, max {errs.max():.3f} px over {len(errs)} corners")
    assert errs.mean() <= mean_max, f"mean corner disagreement {errs.mean():.3f} px"
    assert errs.max() <= max_max, f"max corner disagreement {errs.max():.3f} px"


def test_every_visible_face_over_the_envelope_is_decodable(renderer, spec):
    cam = CameraModel.default()
    checked, wrong = 0, []
    for i in range(144):
        frame = renderer.render(envelope_world(i, 0, cam, spec))
        found = detect_ids(gray(frame.image), spec.marker_family)
        registered = {m["marker_id"] for m in frame.truth["markers"]}
        wrong += [mid for mid in found if mid not in registered]
        for m in frame.truth["markers"]:
            if m["visible"] and m["span_px"] >= 20:
                checked += 1
                assert m["marker_id"] in found, f"frame {i}: visible face {m['marker_id']} ({m['span_px']} px) not decoded"
    assert checked >= 300
    assert not wrong


def test_face_hidden_behind_another_robot_is_not_visible(renderer, spec):
    """Robot 1 straight behind robot 0: its faces face the camera, are in the image, and are hidden."""
    world = World(robots=(Robot.at(0, 0.9, 0.0, 0.0, spec), Robot.at(1, 1.7, 0.0, 0.0, spec)))
    frame = renderer.render(world)
    by_id = {m["marker_id"]: m for m in frame.truth["markers"]}
    front, back = by_id[spec.marker_id(0, 2)], by_id[spec.marker_id(1, 2)]
    assert front["visible"] and front["visible_fraction"] == 1.0
    assert back["facing"] and back["in_image"] and not back["visible"] and back["visible_fraction"] == 0.0
    robots = {r["robot_id"]: r for r in frame.truth["robots"]}
    assert robots[1]["faces"] == [] and 2 in robots[0]["faces"]
    found = detect_ids(gray(frame.image), spec.marker_family)
    assert not set(spec.marker_ids(1)) & set(found)  # and indeed nothing of robot 1 shows
    # half hidden: shifted sideways, part of its rear face shows, and truth says not (fully) visible
    world = World(robots=(Robot.at(0, 0.9, 0.0, 0.0, spec), Robot.at(1, 1.7, 0.20, 0.0, spec)))
    part = {m["marker_id"]: m for m in renderer.render(world).truth["markers"]}[spec.marker_id(1, 2)]
    assert 0.0 < part["visible_fraction"] < 1.0 and not part["visible"]


def test_truth_pose_and_planar_state(renderer, spec):
    cam = CameraModel.default()
    world = World(robots=(Robot.at(2, 1.2, 0.15, 0.4, spec),), T_W_follower=np.eye(4))
    rec = renderer.render(world).truth
    rb = rec["robots"][0]
    p = rb["planar"]
    assert p["e12"] == pytest.approx(math.hypot(1.2, 0.15))
    assert p["alpha12"] == pytest.approx(math.atan2(0.15, 1.2))
    assert p["theta12"] == pytest.approx(0.4)
    T = np.asarray(rb["T_cam_robot"])
    for m in rec["markers"]:
        uv = cam.project(apply_T(T, spec.code_corners(m["face_index"])))
        np.testing.assert_allclose(uv, m["corners"], atol=1e-3)


def test_random_scenes_have_robots_clutter_and_unknown_distractors(renderer, spec):
    cam = CameraModel.default()
    seen_unknown = 0
    for i in range(6):
        world = random_world(i, 3, cam, spec)
        assert 2 <= len(world.robots) <= 4 and len(world.boxes) >= 3
        frame = renderer.render(world)
        found = detect_ids(gray(frame.image), spec.marker_family)
        for m in frame.truth["markers"]:
            if m["robot_id"] is None:
                assert m["unknown"] and spec.lookup(m["marker_id"]) is None
                if m["visible"] and m["span_px"] >= 20:
                    assert m["marker_id"] in found
                    seen_unknown += 1
    assert seen_unknown >= 1


def test_same_seed_same_images(renderer, spec):
    cam = CameraModel.default()
    fx = Effects(noise_sigma=2.0, blur_sigma=0.5)
    a = renderer.render(random_world(1, 5, cam, spec), fx, np.random.default_rng([5, 1, 1])).image
    b = renderer.render(random_world(1, 5, cam, spec), fx, np.random.default_rng([5, 1, 1])).image
    c = renderer.render(random_world(1, 6, cam, spec), fx, np.random.default_rng([6, 1, 1])).image
    np.testing.assert_array_equal(a, b)
    assert np.any(a != c)


def test_effects_do_what_they_say():
    flat = np.full((200, 200, 3), 100, np.uint8)
    noisy = apply_effects(flat, Effects(noise_sigma=5.0), np.random.default_rng(0))
    assert noisy.astype(float).std() == pytest.approx(5.0, rel=0.05)
    assert abs(noisy.astype(float).mean() - 100) < 0.2
    bright = apply_effects(flat, Effects(exposure=2.0))
    assert np.all(bright == 200)
    g = apply_effects(flat, Effects(gamma=2.0))
    assert np.all(g == round(255 * (100 / 255) ** 0.5))
    edge = np.zeros((50, 50, 3), np.uint8)
    edge[:, 25:] = 255
    blurred = apply_effects(edge, Effects(blur_sigma=2.0))
    assert 0 < blurred[25, 24, 0] < 255 and blurred[25, 0, 0] == 0
    with pytest.raises(Exception, match="noise_sigma"):
        Effects(noise_sigma=-1)


def test_distorted_camera_renders_through_the_lens_model(renderer, spec):
    """With radial distortion the truth corners (camera model) and detected corners still agree."""
    cam = CameraModel(K=[[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]], width=640, height=480,
                      dist=[-0.25, 0.06, 0.0, 0.0, 0.0])
    renderer.set_camera(cam)
    try:
        world = World(robots=(Robot.at(0, 0.8, 0.18, 0.3, spec),))
        frame = renderer.render(world)
        found = detect_ids(gray(frame.image), spec.marker_family)
        errs = [np.linalg.norm(refine_quad_edges(gray(frame.image), found[m["marker_id"]], cells=8)
                               - np.asarray(m["corners"]), axis=1)
                for m in frame.truth["markers"] if m["visible"] and m["span_px"] >= 20]
    finally:
        renderer.set_camera(CameraModel.default())
    errs = np.concatenate(errs)
    assert len(errs) >= 8
    # edges are slightly curved under distortion, so the straight-line fit is a little looser
    assert errs.mean() <= 0.3


def test_scene_bounds_under_numpy2(renderer, spec):
    """pyrender 0.1.45 used np.infty in Mesh.bounds (gone in numpy 2); the dependency we ship must not."""
    if int(np.__version__.split(".")[0]) < 2:
        pytest.skip("numpy < 2 installed: np.infty still exists, nothing to exercise")
    from fidtrack.render import meshes

    mesh = meshes.robot_mesh(spec, 0)
    b = mesh.bounds
    assert np.all(np.isfinite(b))
    assert b[1, 2] == pytest.approx(spec.center_height + spec.face_height / 2, abs=1e-6)
    scene = renderer.build_scene(World(robots=(Robot.at(0, 1.0, 0.0, 0.0, spec),)))
    assert np.all(np.isfinite(scene.bounds)) and scene.scale > 0


def test_no_gl_gives_one_line_with_the_fix():
    code = ("import os; os.environ.pop('PYOPENGL_PLATFORM', None)\n"
            "import fidtrack.render.platform as p\n"
            "p._egl_works = lambda: False; p._osmesa_works = lambda: False\n"
            "from fidtrack.vision.errors import GLUnavailableError\n"
            "try:\n    p.choose_platform()\nexcept GLUnavailableError as e:\n    print(e)\n")
    env = {k: v for k, v in __import__("os").environ.items() if k != "PYOPENGL_PLATFORM"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    lines = out.stdout.strip().splitlines()
    assert len(lines) == 1 and "no headless OpenGL" in lines[0] and "apt-get install" in lines[0]
