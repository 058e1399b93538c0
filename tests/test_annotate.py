"""The overlay of `detect --annotate` and `live --record`: per robot its axes where the structure centre
projects (checked against the rendered truth), and a readable label box inside the image."""

import math

import numpy as np
import pytest

from fidtrack.vision.app.annotate import AXIS_COLOURS, annotate, frame_robots, label_box, robot_lines
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.geometry.transforms import apply_T, inv_T, planar_T


def _text_rows(img, box):
    """Heights (px) of the runs of rows holding white text inside ``box``."""
    x0, y0, x1, y1 = box
    bright = (img[y0:y1, x0:x1].min(-1) > 200).any(1)
    runs, n = [], 0
    for b in bright:
        if b:
            n += 1
        elif n:
            runs.append(n)
            n = 0
    return runs + ([n] if n else [])


def test_label_is_readable_and_inside_the_image():
    img = np.full((480, 640, 3), 128, np.uint8)
    rec = {"robot_id": 3, "planar": {"e12": 1.2345, "alpha12": 0.1, "theta12": -0.2},
           "velocity": {"v1": 0.3, "w1": 0.05}}
    lines = robot_lines(rec)
    assert lines == ["robot 3", "e12 1.234 m", "alpha12 +5.7 deg", "theta12 -11.5 deg", "v1 +0.30 m/s",
                     "w1 +0.05 rad/s"]  # rad/s, as the JSON lines and the README
    for anchor in ((320, 200), (5, 5), (630, 470), (-50, 900)):  # near and beyond every edge
        x0, y0, x1, y1, _ = label_box(lines, anchor, img.shape)
        assert 0 <= x0 < x1 < 640 and 0 <= y0 < y1 < 480
    faces = [{"marker_id": 15, "robot_id": 3, "face_index": 0, "corners": [[300, 300], [340, 300], [340, 340],
                                                                               [300, 340]]}]
    out = annotate(img, faces, robots=[rec])
    x0, y0, x1, y1, _ = label_box(lines, (320, 300 - 4), img.shape)
    assert y1 <= 300  # above the faces
    box = out[y0:y1, x0:x1]
    assert (box < 60).all(-1).mean() > 0.6  # dark backing: measured 0.83 of the box (the rest is text)
    rows = _text_rows(out, (x0, y0, x1, y1))
    assert len(rows) == len(lines)
    assert min(rows) >= 12  # letter heights, px at 640x480: measured 13 ("robot 3") to 19 (brackets, descenders)
    assert np.median(rows) >= 14  # measured 16.5


@pytest.mark.gl
def test_axes_at_the_structure_centre_on_a_rendered_frame(renderer, spec):
    """The solved pose's axes start where the truth puts the structure centre (prism axis at the
    face-centre height), and the label box lies inside the image above the faces."""
    from fidtrack.markers.registry import Registry
    from fidtrack.render.effects import CAMERA_LIKE
    from fidtrack.render.world import render_leader
    from fidtrack.vision.pipeline import Pipeline

    cam = CameraModel.default()
    renderer.set_camera(cam)
    leader, follower = (1.3, 0.1, -0.8), (0.0, 0.0, 0.0)  # x axis to the image right, y to the left
    img = render_leader(renderer, spec, 1, leader, follower, CAMERA_LIKE, np.random.default_rng(3))
    pipe = Pipeline(Registry(spec), cam, "lowe", filter_name="dukf")
    res = pipe.process(img, 0.0)
    robots = frame_robots(res)
    assert [r["robot_id"] for r in robots] == [1] and "velocity" in robots[0]
    out = annotate(img, [d.to_dict() for d in res.detections.faces], cam, robots=robots,
                   structure=pipe.registry)
    T_true = inv_T(cam.T_B_C) @ inv_T(planar_T(*follower)) @ planar_T(*leader)
    o = cam.project(apply_T(T_true, np.array([[0, 0, spec.center_height]])))[0]
    u, v = np.rint(o).astype(int)
    assert (out[v - 1:v + 2, u - 1:u + 2] > 230).all()  # the white origin dot (radius 3 px) on the truth
    for k, axis in enumerate(np.eye(3)):  # each axis's colour along the truth's axis, 40-80 % of its length
        tip = cam.project(apply_T(T_true, (np.array([0, 0, spec.center_height]) + 1.5 * spec.apothem * axis)[None]))[0]
        hits = 0
        for f in (0.4, 0.6, 0.8):
            q = np.rint(o + f * (tip - o)).astype(int)
            patch = out[q[1] - 1:q[1] + 2, q[0] - 1:q[0] + 2].reshape(-1, 3).astype(int)
            hits += any(np.abs(p - AXIS_COLOURS[k]).max() < 40 for p in patch)
        assert hits == 3, (k, hits)
    # the label box: inside the image, above the faces and axes, dark, with the pose in it
    faces = np.concatenate([d.corners for d in res.detections.faces])
    lines = robot_lines(robots[0])
    x0, y0, x1, y1, _ = label_box(lines, (0, 0), out.shape)  # only its size
    import cv2

    dark = ((out.max(-1) < 90) & (img.max(-1) >= 90)).astype(np.uint8)  # pixels the annotation darkened
    _, _, stats, _ = cv2.connectedComponentsWithStats(dark)
    bx, by, bw, bh, area = stats[1:][np.argmax(stats[1:, 4])]  # the largest: the backing box
    assert by + bh <= faces[:, 1].min() and bx >= 0 and bx + bw <= out.shape[1]
    assert (bw, bh) == (x1 - x0, y1 - y0)
    assert area > 0.6 * bw * bh  # the rest is the white text: measured 0.86
    assert lines[1] == f"e12 {robots[0]['planar']['e12']:.3f} m"
    assert abs(robots[0]["planar"]["e12"] - math.hypot(1.3, 0.1)) < 0.001  # truth e12: measured 0.0003 m off


@pytest.mark.gl
def test_live_record_draws_the_overlay(renderer, spec, tmp_path):
    """`live --record`: the video has every frame, each with the robot's label box (MJPG-compressed)."""
    import cv2

    from fidtrack.render.effects import CAMERA_LIKE
    from fidtrack.render.world import render_leader
    from fidtrack.vision.app.live import run_live
    from fidtrack.vision.app.sources import FolderSource

    cam = CameraModel.default()
    renderer.set_camera(cam)
    rng = np.random.default_rng(5)
    for k in range(4):
        cv2.imwrite(str(tmp_path / f"f{k:02d}.png"),
                    render_leader(renderer, spec, 0, (1.2 + 0.02 * k, 0.0, 0.1), (0, 0, 0), CAMERA_LIKE, rng))
    video = tmp_path / "run.avi"
    s = run_live(FolderSource(tmp_path), cam, spec, record=video, log=None)
    assert s["frames"] == 4
    cap = cv2.VideoCapture(str(video))
    frames = []
    while True:
        ok, fr = cap.read()
        if not ok:
            break
        frames.append(fr)
    cap.release()
    assert len(frames) == 4
    src = cv2.imread(str(tmp_path / "f03.png"))
    darker = (frames[-1].astype(int).max(-1) < 90) & (src.max(-1) >= 90)
    assert darker[:240].sum() > 10000  # the label box above the robot: measured ~21000 px


@pytest.mark.gl
def test_detect_annotate_draws_the_robot(renderer, spec, tmp_path):
    """`detect --annotate` with a calibration: the same overlay (label box above the robot, its e12)."""
    import cv2

    from fidtrack.markers.registry import Registry
    from fidtrack.render.effects import CAMERA_LIKE
    from fidtrack.render.world import render_leader
    from fidtrack.vision.app.detect_run import DetectOptions, process_frame

    cam = CameraModel.default()
    renderer.set_camera(cam)
    img = render_leader(renderer, spec, 2, (1.1, -0.05, 0.2), (0, 0, 0), CAMERA_LIKE, np.random.default_rng(2))
    rec = process_frame(img, "frame.png", DetectOptions(registry=Registry(spec), camera=cam, annotate_dir=tmp_path))
    assert rec["ok"] and rec["robots"][0]["planar"]["e12"] == pytest.approx(math.hypot(1.1, 0.05), abs=0.01)
    out = cv2.imread(str(tmp_path / "frame.png"))
    darker = (out.max(-1) < 90) & (img.max(-1) >= 90)
    lines = robot_lines(rec["robots"][0])
    assert len(lines) == 4  # no velocities without a filter
    x0, y0, x1, y1, _ = label_box(lines, (0, 0), out.shape)
    assert darker.sum() > 0.6 * (x1 - x0) * (y1 - y0)  # measured 0.86 of the box


def test_zeros_are_written_without_a_sign():
    rec = {"robot_id": 0, "planar": {"e12": 1.0, "alpha12": -1e-4, "theta12": 4e-4},
           "velocity": {"v1": -0.001, "w1": 0.004}}
    assert robot_lines(rec)[2:] == ["alpha12 0.0 deg", "theta12 0.0 deg", "v1 0.00 m/s", "w1 0.00 rad/s"]
    rec["planar"]["alpha12"] = math.radians(-0.06)
    assert robot_lines(rec)[2] == "alpha12 -0.1 deg"


def test_the_label_box_covers_no_face_or_axis_where_there_is_no_room_above():
    """Faces at the image's top edge: the box goes below them (it used to be pushed down over them)."""
    from fidtrack.vision.app.annotate import place_label

    img = np.full((480, 640, 3), 128, np.uint8)
    rec = {"robot_id": 3, "planar": {"e12": 1.2, "alpha12": 0.1, "theta12": -0.2}}
    corners = [[300, 10], [340, 10], [340, 50], [300, 50]]
    lines = robot_lines(rec)
    a = place_label(lines, np.array(corners, float), img.shape, 4)
    x0, y0, x1, y1, _ = label_box(lines, a, img.shape)
    assert y0 > 50 and 0 <= x0 < x1 < 640 and y1 < 480  # below the faces, inside the image
    out = annotate(img, [{"marker_id": 15, "robot_id": 3, "face_index": 0, "corners": corners}], robots=[rec])
    assert (out[y0:y1, x0:x1] < 60).all(-1).mean() > 0.6  # the dark box is drawn there


def _outline_colour(out, corners):
    """The colour on the middle of a face's left edge."""
    (u0, v0), (_, v1) = np.asarray(corners)[0], np.asarray(corners)[3]
    return tuple(int(c) for c in out[int((v0 + v1) / 2), int(u0)])


def test_an_id_without_a_structure_is_not_drawn_as_a_distractor():
    """No structure given: every decoded id is "unknown" for want of a registry, drawn blue; with a structure an
    unknown id is a distractor, drawn red."""
    from fidtrack.markers.structure import load_structure
    from fidtrack.vision.app.annotate import DISTRACTOR, NO_STRUCTURE

    img = np.full((480, 640, 3), 255, np.uint8)
    corners = [[200, 200], [280, 200], [280, 280], [200, 280]]
    m = [{"marker_id": 7, "robot_id": None, "face_index": None, "unknown": True, "corners": corners}]
    near = lambda a, b: max(abs(x - y) for x, y in zip(a, b)) < 40  # noqa: E731 - the outline is antialiased
    assert near(_outline_colour(annotate(img, m), corners), NO_STRUCTURE)
    assert near(_outline_colour(annotate(img, m, structure=load_structure()), corners), DISTRACTOR)


def test_face_ids_read_against_their_box():
    """Each face's id is drawn on a box of the outline's colour in black or white: the two colours of the id's
    box differ in luminance by at least 100 grey levels (the dark green ids on a black halo were hard to read)."""
    from fidtrack.vision.app.annotate import DISTRACTOR, FLAGGED, KNOWN

    img = np.full((480, 640, 3), 128, np.uint8)
    corners = [[200, 200], [280, 200], [280, 280], [200, 280]]
    for flags, col in (({"robot_id": 0, "face_index": 1}, KNOWN), ({"unknown": True}, DISTRACTOR),
                       ({"robot_id": 0, "face_index": 1, "flagged": True}, FLAGGED)):
        m = {"marker_id": 1, "corners": corners, "robot_id": None, "face_index": None, **flags}
        from fidtrack.markers.structure import load_structure

        out = annotate(img, [m], structure=load_structure())
        inner = out[205:275, 205:275]  # inside the outline: the id's box and its text
        ys, xs = np.nonzero(np.all(inner == col, axis=-1))
        assert len(ys) > 200, flags  # the box in the outline's colour
        box = inner[ys.min():ys.max() + 1, xs.min():xs.max() + 1].reshape(-1, 3).astype(int)
        lum = box @ [0.114, 0.587, 0.299]
        on_box = np.all(box == col, axis=1)
        ink = lum[~on_box & (np.abs(lum - lum[on_box].mean()) > 20)]
        assert len(ink) > 30 and abs(np.median(ink) - lum[on_box].mean()) >= 100, flags


def test_the_label_box_goes_where_no_axis_runs_when_nothing_around_is_free():
    """A tall z axis up to the image's top and a y axis out to the left edge (the demo's tiles): the box goes
    into a free corner of the image rather than over the z axis."""
    from fidtrack.vision.app.annotate import place_label

    shape = (360, 480, 3)
    rec = {"robot_id": 0, "planar": {"e12": 1.0, "alpha12": 0.0, "theta12": 0.3}}
    lines = robot_lines(rec)
    o = np.array([240.0, 240.0])
    f = np.linspace(0, 1, 25)[:, None]
    pts = np.concatenate([o + f * (np.array([240.0, 2.0]) - o), o + f * (np.array([0.0, 240.0]) - o),
                          np.array([[150, 180], [330, 180], [330, 330], [150, 330]], float)])
    a = place_label(lines, pts, shape, 4)
    x0, y0, x1, y1, _ = label_box(lines, a, shape)
    assert not ((pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1)).any()
