"""Camera calibration: board files, the printable board, the coverage refusal,
and the calibration itself against known intrinsics (numeric views, warped images, rendered views)."""

from __future__ import annotations

import json
import math
import re

import cv2
import numpy as np
import pytest

from fidtrack.vision.app.cli import main as cli
from fidtrack.vision.camera.calibration import (
    REGION_NAMES,
    BoardSpec,
    BoardView,
    board_from_dict,
    calibrate,
    check_coverage,
    detect_board,
    load_board,
    region_of,
    select_views,
)
from fidtrack.vision.camera.files import load_camera
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.errors import CalibrationError, CalibrationViewsError

TRUE_K = [[1000.0, 0.0, 641.3], [0.0, 1003.0, 477.8], [0.0, 0.0, 1.0]]
TRUE_DIST = [-0.2, 0.05, 0.0, 0.0, 0.0]


def true_camera(dist=TRUE_DIST) -> CameraModel:
    return CameraModel(K=TRUE_K, width=1280, height=960, dist=dist, name="truth")


def board_pose(rng, cam: CameraModel, board: BoardSpec, target, span, max_tilt_deg=45.0) -> np.ndarray:
    """T_C_board with the board centre on the ray through pixel ``target``, spanning ``span`` of the width."""
    T = np.eye(4)
    phi, tilt = rng.uniform(0, 2 * math.pi), math.radians(rng.uniform(0, max_tilt_deg))
    R = cv2.Rodrigues(np.array([math.cos(phi), math.sin(phi), 0.0]) * tilt)[0]
    R = R @ cv2.Rodrigues(np.array([0, 0, 1.0]) * math.radians(rng.uniform(-30, 30)))[0]
    depth = cam.K[0, 0] * board.size_m[0] / (span * cam.width)
    centre = np.array([board.size_m[0] / 2, board.size_m[1] / 2, 0.0])
    T[:3, :3] = R
    T[:3, 3] = cam.unproject(np.asarray(target, float)[None])[0] * depth - R @ centre
    return T


def numeric_views(cam, board, n, rng, noise_px, region=None, span=(0.35, 0.7)):
    """Views made by projecting the board corners with ``cam`` (+ Gaussian noise), no images."""
    views = []
    P = board.corners_3d
    while len(views) < n:
        if region is None:
            target = rng.uniform([0, 0], [cam.width, cam.height])
        else:
            target = rng.uniform(*region)
        T = board_pose(rng, cam, board, target, rng.uniform(*span), max_tilt_deg=45.0 if region is None else 20.0)
        uv = cam.project(P @ T[:3, :3].T + T[:3, 3])
        ok = cam.in_image(uv, margin=3)
        if ok.sum() < 8:
            continue
        views.append(BoardView(ids=np.flatnonzero(ok), corners=uv[ok] + rng.normal(0, noise_px, (ok.sum(), 2)),
                               object_points=P[ok], name=f"v{len(views)}"))
    return views


# ---------------------------------------------------------------- board files and the printable board
def test_board_yaml_round_trip_and_unknown_key(tmp_path):
    b = BoardSpec(squares_x=6, squares_y=4, square_length=0.03, marker_length=0.022, dictionary="DICT_4X4_50")
    p = tmp_path / "b.yaml"
    p.write_text(b.to_yaml())
    assert load_board(p) == b
    with pytest.raises(CalibrationError, match=r"unknown key 'square_lenght' \(did you mean 'square_length'\?\)"):
        board_from_dict({**b.to_dict(), "square_lenght": 0.03})
    with pytest.raises(CalibrationError, match="smaller than square_length"):
        BoardSpec(square_length=0.03, marker_length=0.03)
    with pytest.raises(CalibrationError, match="needs 35 markers; DICT_4X4_50 has 50|DICT_X"):
        BoardSpec(dictionary="DICT_X")


@pytest.mark.parametrize("board", [BoardSpec(), BoardSpec(squares_x=6, squares_y=4, legacy_pattern=True),
                                   BoardSpec(5, 4, 0.03, 0.021, "DICT_4X4_50")], ids=["default", "legacy", "4x4"])
def test_printed_board_equals_opencvs_board_image(board):
    """The PDF's vector rectangles, rasterised, are OpenCV's generateImage pixel for pixel (independent drawing)."""
    from fidtrack.render.calibration import texels_per_square
    from fidtrack.vision.app.board_pdf import board_rects

    pps = texels_per_square(board)
    ref = board.cv_board().generateImage((board.squares_x * pps, board.squares_y * pps), marginSize=0, borderBits=1)
    img = np.full_like(ref, 255)
    s = pps / (board.square_length * 1000)
    for x, y, w, h in board_rects(board):
        img[round(y * s):round((y + h) * s), round(x * s):round((x + w) * s)] = 0
    assert np.array_equal(img, ref)


def test_calibrate_board_command_writes_a4_pdf_and_yaml(tmp_path, capsys):
    out = tmp_path / "board.pdf"
    assert cli(["calibrate", "board", "--out", str(out)]) == 0
    pdf = out.read_bytes()
    box = [float(v) for v in re.search(rb"/MediaBox \[ ([\d. ]+) \]", pdf).group(1).split()]
    # A4 in points, landscape: the default board (245 x 175 mm) does not fit portrait with its margins, and
    # prints upright on the page turned (tests/test_calibrate_mount.py checks its orientation and origin)
    np.testing.assert_allclose(box, [0, 0, 297 / 25.4 * 72, 210 / 25.4 * 72], atol=0.01)
    assert load_board(tmp_path / "board.yaml") == BoardSpec()
    # 0.04 m squares (280 x 200 mm) do not fit letter with margins and the caption: refused, the fix named
    code = cli(["calibrate", "board", "--out", str(tmp_path / "big.pdf"), "--square", "0.04", "--paper", "letter"])
    assert code == 2
    assert "does not fit letter" in capsys.readouterr().err and not (tmp_path / "big.pdf").exists()


# ---------------------------------------------------------------- coverage
def test_region_names_and_grid():
    uv = np.array([[0, 0], [639.5, 10], [1279, 0], [10, 480], [640, 480], [1279, 480], [0, 959], [640, 959],
                   [1279, 959]])
    assert [REGION_NAMES[r] for r in region_of(uv, (1280, 960))] == list(REGION_NAMES)


def test_views_covering_only_the_centre_are_refused_naming_the_regions(rng):
    cam, board = true_camera(), BoardSpec()
    views = numeric_views(cam, board, 20, rng, 0.05, region=([600, 450], [680, 510]), span=(0.22, 0.28))
    with pytest.raises(CalibrationViewsError) as e:
        calibrate(views, cam.size)
    missing = re.search(r"leave the (.*) of the image uncovered", str(e.value)).group(1).split(", ")
    assert sorted(missing) == sorted(set(REGION_NAMES) - {"centre"})
    assert e.value.exit_code == 2
    spread = numeric_views(cam, board, 9, rng, 0.05)
    with pytest.raises(CalibrationViewsError, match=r"only 5 distinct view\(s\).*need >= 10"):
        check_coverage(spread[:5], cam.size, min_views_per_region=0)


def warped_image(board: BoardSpec, cam: CameraModel, T_C_board: np.ndarray, pps: int = 70) -> np.ndarray:
    """A pinhole picture of the board by a homography (no GL): texel centres at ((i + 0.5) / pps) squares."""
    img = board.cv_board().generateImage((board.squares_x * pps, board.squares_y * pps), marginSize=0, borderBits=1)
    m = pps // 2
    img = np.pad(img, m, constant_values=255)
    s = board.square_length / pps
    S = np.array([[s, 0, (0.5 - m) * s], [0, s, (0.5 - m) * s], [0, 0, 1]])
    H = cam.K @ np.column_stack([T_C_board[:3, 0], T_C_board[:3, 1], T_C_board[:3, 3]]) @ S
    return cv2.warpPerspective(img, H, cam.size, flags=cv2.INTER_AREA, borderValue=110)


@pytest.mark.parametrize("kind", ["folder", "video"])
def test_calibrate_command_refuses_centre_only_photos(tmp_path, rng, capsys, kind):
    """End to end on images (a folder, or an MJPG video): the board only in the middle exits 2 naming the
    bare regions."""
    cam, board = true_camera(dist=[]), BoardSpec()
    (tmp_path / "b.yaml").write_text(board.to_yaml())
    images = []
    for i in range(12):
        T = board_pose(rng, cam, board, rng.uniform([600, 450], [680, 510]), 0.28, max_tilt_deg=25)
        images.append(warped_image(board, cam, T))
    if kind == "folder":
        src = tmp_path / "photos"
        src.mkdir()
        for i, img in enumerate(images):
            cv2.imwrite(str(src / f"{i:02d}.png"), img)
    else:
        src = tmp_path / "board.avi"
        vw = cv2.VideoWriter(str(src), cv2.VideoWriter_fourcc(*"MJPG"), 10, cam.size)
        assert vw.isOpened()
        for img in images:
            vw.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
        vw.release()
    code = cli(["calibrate", "--source", str(src), "--board", str(tmp_path / "b.yaml"), "--out",
                str(tmp_path / "cam.yaml"), "--report", str(tmp_path / "rep")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert "top-left, top, top-right, left, right, bottom-left, bottom, bottom-right of the image uncovered" in err
    assert not (tmp_path / "cam.yaml").exists()
    assert [p.name for p in (tmp_path / "rep").iterdir()] == ["coverage.png"]  # the map of what was covered


def test_view_selection_drops_repeats_and_keeps_new_coverage(rng):
    """A video-like run: 10 copies of one view, then new views; only views that add coverage or tilt stay."""
    cam, board = true_camera(), BoardSpec()
    views = numeric_views(cam, board, 6, rng, 0.05)
    run = [views[0]] * 10 + views[1:]
    keep = select_views(run, cam.size)
    assert keep[:4] == [0, 1, 2, 3] and not set(keep) & set(range(4, 10))  # per_cell = 4 hits per cell
    assert set(range(10, 15)) <= set(keep)


# ---------------------------------------------------------------- the calibration, no GL
def test_calibration_of_numeric_views_recovers_the_camera(rng):
    """Exact projections + 0.1 px noise: K and k1 against the truth (no images, no GL)."""
    cam, board = true_camera(), BoardSpec()
    views = numeric_views(cam, board, 40, rng, 0.1)
    res = calibrate([views[i] for i in select_views(views, cam.size)], cam.size)
    assert abs(res.K[0, 0] / 1000.0 - 1) < 1.5e-3  # measured 0.060 %
    assert abs(res.K[1, 1] / 1003.0 - 1) < 1.5e-3  # measured 0.041 %
    assert abs(res.K[0, 2] - 641.3) < 1.5 and abs(res.K[1, 2] - 477.8) < 1.5  # measured 0.74, 0.59 px
    assert abs(res.dist[0] / -0.2 - 1) < 0.015  # measured 0.52 %
    assert 0.8 < res.rms / (0.1 * math.sqrt(2)) < 1.05  # 2-D RMS of the noise less the fit: measured 0.93
    # the reported standard deviations are consistent with the actual errors (measured 1.4 sigma for cx)
    assert abs(res.K[0, 2] - 641.3) < 3 * res.std["cx"] and abs(res.K[0, 0] - 1000.0) < 3 * res.std["fx"]


def test_fisheye_model_recovers_an_equidistant_camera(rng):
    board = BoardSpec()
    K, D = np.array(TRUE_K), np.array([0.05, -0.01, 0.002, 0.0])
    P = board.corners_3d
    views = []
    while len(views) < 30:
        T = board_pose(rng, true_camera(dist=[]), board, rng.uniform([0, 0], [1280, 960]), rng.uniform(0.35, 0.7))
        uv = cv2.fisheye.projectPoints(P.reshape(-1, 1, 3), cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], K, D)[0]
        uv = uv.reshape(-1, 2)
        ok = (uv[:, 0] > 2) & (uv[:, 0] < 1277) & (uv[:, 1] > 2) & (uv[:, 1] < 957)
        if ok.sum() >= 8:
            views.append(BoardView(np.flatnonzero(ok), uv[ok] + rng.normal(0, 0.05, (ok.sum(), 2)), P[ok]))
    res = calibrate(views, (1280, 960), model="fisheye")
    np.testing.assert_allclose(res.K, K, rtol=0, atol=1.0)  # measured: within 0.32 px
    assert res.dist.shape == (4,) and abs(res.dist[0] - 0.05) < 0.008  # measured 0.0026
    with pytest.raises(CalibrationError, match="no fisheye"):
        res.camera()


# ---------------------------------------------------------------- the calibration of rendered views (GL)
@pytest.mark.gl
def test_calibration_of_rendered_views_recovers_the_rendered_camera(tmp_path):
    """36 rendered 1280x960 views (skew 0, k1 = -0.2, k2 = 0.05) through `fidtrack render` and `fidtrack
    calibrate`, against the intrinsics they were rendered with; the corner noise measured on its own."""
    from fidtrack.markers.structure import load_structure
    from fidtrack.vision.errors import GLUnavailableError
    from fidtrack.vision.app.render_run import render_to_dir

    cam, board = true_camera(), BoardSpec()
    try:
        from fidtrack.render.renderer import SceneRenderer

        renderer = SceneRenderer(cam, supersample=2)
    except GLUnavailableError as e:  # as the shared renderer fixture: the render tests need GL, never a skip
        pytest.fail(f"headless OpenGL is required for the render tests: {e}")
    views_dir = tmp_path / "views"
    render_to_dir(views_dir, "calibration", 36, 0, cam, load_structure(), renderer=renderer, board=board)
    (tmp_path / "board.yaml").write_text(board.to_yaml())
    out, rep = tmp_path / "cam.yaml", tmp_path / "report"
    assert cli(["calibrate", "--source", str(views_dir), "--board", str(tmp_path / "board.yaml"), "--out", str(out),
                "--report", str(rep)]) == 0
    got = load_camera(out)
    # rendered corner noise, independent of the calibration: detected vs the true corners projected by the truth
    errs = []
    for line in (views_dir / "truth.jsonl").read_text().splitlines():
        rec = json.loads(line)
        v = detect_board(cv2.imread(str(views_dir / rec["image"]), cv2.IMREAD_GRAYSCALE), board)
        if v is not None:
            errs.append(v.corners - np.asarray(rec["boards"][0]["corners"])[v.ids])
    e = np.vstack(errs)
    noise = math.sqrt(np.mean(np.sum(e * e, axis=1)))
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    rms = fs.getNode("avg_reprojection_error").real()
    sd = dict(zip(fs.getNode("std_deviations_order").string().split(),
                  fs.getNode("std_deviations_intrinsics").mat().ravel()))
    fs.release()
    K = got.K
    # Each error against the estimate's own spread (OpenCV's standard deviations from the same views, sd), not
    # against this one seed's error: a bound at 3x a lucky 0.03 px would test the draw, not the calibration.
    # bench/bench_calibration.py's six seeds reach at most 1.7 sd (fx, seed 4: 0.46 px) and 1.5 sd (cx, seed 3:
    # 0.44 px at sd 0.29); the bound, 3 sd, is within 2x of that worst seed. Seed 0 here, measured: fx 0.2 sd,
    # fy 0.3, cx 0.1, cy 0.65, k1 0.1. The targets themselves (fx, fy 0.2 %, cx, cy 0.5 px, k1 3 %) are the
    # bench's, on its worst seed (docs/calibration.md).
    errs_sd = {"fx": abs(K[0, 0] - 1000.0) / sd["fx"], "fy": abs(K[1, 1] - 1003.0) / sd["fy"],
               "cx": abs(K[0, 2] - 641.3) / sd["cx"], "cy": abs(K[1, 2] - 477.8) / sd["cy"],
               "k1": abs(got.dist[0] + 0.2) / sd["k1"]}
    assert all(v < 3.0 for v in errs_sd.values()), errs_sd
    assert 0.2 < sd["cx"] < 0.4 and sd["k1"] < 1e-3, sd  # measured 0.27 px, 5e-4: the spread the bound stands on
    assert noise < 0.12  # measured 0.043 px RMS (the bench's seeds: 0.043-0.055)
    assert 0.75 * noise < rms < 1.05 * noise  # measured 0.893 x (the bench's seeds 0.83-0.89): a fit with free
    # parameters sits below the noise, by a fraction set by the views' degrees of freedom
    assert {p.name for p in rep.iterdir()} == {"per_view_rms.png", "coverage.png", "residuals.png",
                                               "calibration.json"}


@pytest.mark.parametrize("argv, msg", [
    (["render", "--scenes", "calibration", "--out", "x"], "needs --board board.yaml"),
    (["calibrate", "--out", "cam.yaml"], "needs --source DIR|VIDEO and --board"),
    (["calibrate", "board", "--out", "board.png"], "must be a .pdf"),
    (["calibrate", "board", "--out", "b.pdf", "--squares", "7by5"], "must look like 7x5"),
])
def test_calibration_usage_errors_exit_2_with_the_fix(tmp_path, monkeypatch, capsys, argv, msg):
    monkeypatch.chdir(tmp_path)
    assert cli(argv) == 2
    err = capsys.readouterr().err.strip()
    assert msg in err and len(err.splitlines()) == 1, err
