"""`fidtrack calibrate mount`: the camera mount from one photo of the board on the ground, against the
synthetic camera with a known mount; and the calibration file edited with every other key kept."""

import math
import re

import cv2
import numpy as np
import pytest

from fidtrack.vision.app.cli import main
from fidtrack.vision.camera.files import load_camera, save_camera_info, save_opencv_yaml, write_mount
from fidtrack.vision.camera.calibration import BoardSpec, board_on_floor
from fidtrack.vision.camera.model import CameraModel, default_mount


def _rot(axis, deg):
    return cv2.Rodrigues(np.asarray(axis, float) * math.radians(deg))[0]


def _true_mount():
    """A camera 0.08 m ahead, 0.02 m right, 0.22 m up, pitched 25 deg down, turned 3 deg left, rolled 1 deg:
    the rotation about B's axes applied to the forward-looking camera's axes."""
    T = np.eye(4)
    T[:3, :3] = _rot((0, 0, 1), 3.0) @ _rot((0, 1, 0), 25.0) @ _rot((1, 0, 0), 1.0) @ default_mount()[:3, :3]
    T[:3, 3] = (0.08, -0.02, 0.22)
    return T


#: the board lying upright for the camera: origin (its printed top-left corner) 0.55 m ahead and 0.12 m left,
#: 3 mm above the ground (the board's thickness); written out by hand from that description: its x axis
#: (top edge, read left to right) points to the robot's right, its y axis (down the page) towards the robot,
#: its z axis (into the board) down
T_B_BOARD = np.array([[0.0, -1.0, 0.0, 0.55], [-1.0, 0.0, 0.0, 0.12], [0.0, 0.0, -1.0, 0.003], [0, 0, 0, 1]])


def test_board_on_floor_is_the_described_placement():
    np.testing.assert_allclose(board_on_floor(0.55, 0.12, -math.pi / 2, 0.003), T_B_BOARD, atol=1e-12)


@pytest.mark.gl
def test_mount_recovered_from_one_rendered_photo(renderer, tmp_path, capsys):
    from fidtrack.render.calibration import floor_world
    from fidtrack.render.effects import CAMERA_LIKE

    truth = _true_mount()
    cam = CameraModel(K=np.array([[520.0, 0, 322.0], [0, 518.0, 236.0], [0, 0, 1]]), width=640, height=480,
                      dist=np.array([-0.12, 0.03, 0, 0, 0]), T_B_C=truth)
    board = BoardSpec()
    (tmp_path / "board.yaml").write_text(board.to_yaml())
    save_opencv_yaml(cam.with_(T_B_C=default_mount()), tmp_path / "camera.yaml", rms=0.2)
    text = (tmp_path / "camera.yaml").read_text()
    (tmp_path / "camera.yaml").write_text(re.sub(r"^T_B_C:.*?(?=^\S|\Z)", "", text, flags=re.MULTILINE | re.DOTALL))
    renderer.set_camera(cam)
    img = renderer.render(floor_world(board, T_B_BOARD), CAMERA_LIKE, np.random.default_rng(1)).image[:, :, ::-1]
    cv2.imwrite(str(tmp_path / "photo.png"), np.ascontiguousarray(img))
    out = tmp_path / "mounted.yaml"
    assert main(["calibrate", "mount", "--image", str(tmp_path / "photo.png"), "--calib", str(tmp_path / "camera.yaml"),
                 "--board", str(tmp_path / "board.yaml"), "--board-x", "0.55", "--board-y", "0.12",
                 "--board-yaw", "-90", "--board-height", "0.003", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "0.080 m forward" in printed or "0.079 m forward" in printed or "0.081 m forward" in printed
    got = load_camera(out)
    dt = np.linalg.norm(got.T_B_C[:3, 3] - truth[:3, 3])
    dR = np.degrees(np.linalg.norm(cv2.Rodrigues(got.T_B_C[:3, :3] @ truth[:3, :3].T)[0]))
    print(f"mount error: {dt * 1000:.2f} mm, {dR:.3f} deg")
    assert dt < 0.0015, dt  # measured 0.40 mm (bench/bench_mount.py: 0.35-0.53 mm at this placement)
    assert dR < 0.15, dR  # measured 0.058 deg (bench: 0.045-0.068)
    np.testing.assert_allclose(got.K, cam.K)
    assert re.search(r"pitch \+2[45]\.\d\d deg", printed)


def test_write_mount_keeps_every_other_key(tmp_path):
    cam = CameraModel.default()
    T = _true_mount()
    save_opencv_yaml(cam, tmp_path / "c.yaml", rms=0.31, std={"fx": 0.5, "fy": 0.6})
    before = (tmp_path / "c.yaml").read_text()
    write_mount(tmp_path / "c.yaml", T)  # in place: the old T_B_C block replaced
    after = (tmp_path / "c.yaml").read_text()
    block = re.compile(r"^T_B_C:.*?(?=^\S|\Z)", re.MULTILINE | re.DOTALL)
    assert after.count("T_B_C") == 1 and "std_deviations_order" in after and "avg_reprojection_error" in after
    assert block.sub("", before) == block.sub("", after)  # everything but the mount unchanged
    np.testing.assert_allclose(load_camera(tmp_path / "c.yaml").T_B_C, T, atol=1e-12)
    save_camera_info(cam, tmp_path / "ros.yaml", rms=0.3)
    write_mount(tmp_path / "ros.yaml", T, tmp_path / "ros2.yaml")
    np.testing.assert_allclose(load_camera(tmp_path / "ros2.yaml").T_B_C, T, atol=1e-12)
    assert "T_B_C" not in (tmp_path / "ros.yaml").read_text()


def test_no_board_in_the_photo_is_one_line_and_exit_2(tmp_path, capsys):
    save_opencv_yaml(CameraModel.default(), tmp_path / "c.yaml")
    (tmp_path / "board.yaml").write_text(BoardSpec().to_yaml())
    cv2.imwrite(str(tmp_path / "blank.png"), np.full((480, 640), 200, np.uint8))
    args = ["calibrate", "mount", "--image", str(tmp_path / "blank.png"), "--calib", str(tmp_path / "c.yaml"),
            "--board", str(tmp_path / "board.yaml"), "--board-x", "0.5", "--board-y", "0", "--board-yaw", "-90"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "board" in err and "not found" in err and "Traceback" not in err
    assert main(args[:-2]) == 2
    assert "--board-yaw" in capsys.readouterr().err


def test_printed_origin_mark_is_the_board_frame_origin(tmp_path):
    """On the printed board (rasterised at 200 dpi), the detector's corner 0, at (s, s) in the board frame,
    lies one square from the marked origin along the marked x and y arrows."""
    pdfium = pytest.importorskip("pypdfium2", reason="rasterising the PDF needs pypdfium2 (the test extra)")
    from fidtrack.vision.app.board_pdf import layout, write_board_pdf
    from fidtrack.vision.camera.calibration import detect_board

    board = BoardSpec()
    write_board_pdf(board, tmp_path / "b.pdf")
    doc = pdfium.PdfDocument(str(tmp_path / "b.pdf"))
    rgb = np.asarray(doc[0].render(scale=200 / 72).to_numpy())[..., :3].astype(int)
    doc.close()
    k = 200 / 25.4
    red = (rgb[..., 0] > 120) & (rgb[..., 1] < 90) & (rgb[..., 2] < 90)  # the mark (pdfium renders BGR or RGB)
    red |= (rgb[..., 2] > 120) & (rgb[..., 1] < 90) & (rgb[..., 0] < 90)
    assert red.sum() > 100
    _, turned, (x0, y0) = layout(board, "a4")
    H = board.size_m[1] * 1000
    o = np.array([x0 + H, y0]) if turned else np.array([x0, y0])
    ex = np.array([0.0, 1.0]) if turned else np.array([1.0, 0.0])
    ey = np.array([-1.0, 0.0]) if turned else np.array([0.0, 1.0])
    ys, xs = np.nonzero(red)
    # the arrows start 2.5 mm outside the corner: the red pixels nearest the origin are within ~3.5 mm of it
    assert np.min(np.hypot(xs / k - o[0], ys / k - o[1])) < 3.6
    view = detect_board(cv2.cvtColor(rgb.astype(np.uint8), cv2.COLOR_RGB2GRAY), board)
    assert view is not None and len(view.ids) == board.n_corners
    s = board.square_length * 1000
    c0 = view.corners[list(view.ids).index(0)] / k
    print("corner 0 off by", np.abs(c0 - (o + s * ex + s * ey)).max(), "mm")
    np.testing.assert_allclose(c0, o + s * ex + s * ey, atol=0.15)  # measured 0.05 mm
    c1 = view.corners[list(view.ids).index(1)] / k  # corner 1 is one square further along x
    np.testing.assert_allclose(c1 - c0, s * ex, atol=0.3)


@pytest.mark.parametrize("paper", ["a4", "letter"])
def test_the_default_board_prints_upright_with_its_origin_top_left(tmp_path, paper):
    """As ``--board-x`` is measured ("from its printed top-left chessboard corner", x along the top edge left
    to right): on the rasterised print, the detector's corner 0 is the top-left corner of the grid and
    corner 1 lies to its right (the default board used to print turned, its origin top right)."""
    pdfium = pytest.importorskip("pypdfium2", reason="rasterising the PDF needs pypdfium2 (the test extra)")
    from fidtrack.vision.app.board_pdf import write_board_pdf
    from fidtrack.vision.camera.calibration import detect_board

    board = BoardSpec()
    write_board_pdf(board, tmp_path / "b.pdf", paper=paper)
    doc = pdfium.PdfDocument(str(tmp_path / "b.pdf"))
    rgb = np.asarray(doc[0].render(scale=150 / 72).to_numpy())[..., :3].astype(np.uint8)
    doc.close()
    view = detect_board(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), board)
    assert view is not None and len(view.ids) == board.n_corners
    c = {int(i): p for i, p in zip(view.ids, view.corners)}
    assert np.argmin(view.corners.sum(1)) == list(view.ids).index(0)  # corner 0: the grid's top left
    d = c[1] - c[0]
    assert d[0] > 0 and abs(d[1]) < 0.05 * d[0]  # x: to the right along the top edge


def test_the_board_command_of_commands_md_runs_as_written_with_the_defaults(tmp_path):
    """docs/commands.md's ``fidtrack calibrate board`` line, run as written in a scratch folder: accepted, and the
    values it spells out are the board's defaults (it showed 0.04 / 0.03, which were neither the defaults nor
    accepted)."""
    import re
    import shlex
    import subprocess
    import sys

    from tests.conftest import REPO

    doc = (REPO / "docs" / "commands.md").read_text()
    line = next(x for x in doc.splitlines() if x.startswith("fidtrack calibrate board "))
    args = shlex.split(line.split("#")[0])
    r = subprocess.run([sys.executable, "-m", "fidtrack.vision.app.cli", *args[1:]], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "board.pdf").stat().st_size > 1000
    from fidtrack.vision.camera.calibration import load_board

    written = load_board(tmp_path / "board.yaml")
    d = BoardSpec()
    val = dict(zip(args[1::2], args[2::2]))
    assert val["--squares"] == f"{d.squares_x}x{d.squares_y}"
    assert float(val["--square"]) == pytest.approx(d.square_length)
    assert float(val["--marker"]) == pytest.approx(d.marker_length)
    assert (written.squares_x, written.squares_y) == (d.squares_x, d.squares_y)
    assert written.square_length == pytest.approx(d.square_length)
    assert written.marker_length == pytest.approx(d.marker_length)
    assert re.search(r"--paper a4\b", line)


@pytest.mark.gl
def test_render_floor_scene_is_the_board_at_the_given_place(tmp_path, capsys):
    """`fidtrack render --scenes floor` puts the board where `calibrate mount`'s options say: its truth is the
    hand-written placement above seen from the default mount, and the photo it writes is the camera's size."""
    (tmp_path / "board.yaml").write_text(BoardSpec().to_yaml())
    out = tmp_path / "floor"
    assert main(["render", "--out", str(out), "--scenes", "floor", "--board", str(tmp_path / "board.yaml"),
                 "--board-x", "0.55", "--board-y", "0.12", "--board-yaw", "-90", "--board-height", "0.003"]) == 0
    assert "rendered 1 frame(s)" in capsys.readouterr().out  # one photo by default
    lines = (out / "truth.jsonl").read_text().splitlines()
    assert len(lines) == 1
    import json

    rec = json.loads(lines[0])
    assert rec["image"] == "floor_000000.png" and rec["scenes"] == "floor"
    np.testing.assert_allclose(rec["boards"][0]["T_cam_board"], np.linalg.inv(default_mount()) @ T_B_BOARD, atol=1e-9)
    img = cv2.imread(str(out / rec["image"]))
    assert img.shape == (480, 640, 3)
    assert json.loads((out / "render.json").read_text())["floor"] == {"x": 0.55, "y": 0.12,
                                                                    "yaw": pytest.approx(-math.pi / 2), "height": 0.003}


def test_render_floor_options_refused_where_they_do_nothing(tmp_path, capsys):
    (tmp_path / "board.yaml").write_text(BoardSpec().to_yaml())
    assert main(["render", "--out", str(tmp_path / "a"), "--scenes", "floor"]) == 2
    assert "--scenes floor needs --board" in capsys.readouterr().err
    assert main(["render", "--out", str(tmp_path / "b"), "--scenes", "envelope", "--board-x", "0.5"]) == 2
    assert "only used with --scenes floor" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() or not any((tmp_path / "a").iterdir())
