"""What a new user trips on (issue 31): outputs never overwrite other files, the command line's messages,
calibration and wrong-file messages, paths."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fidtrack.vision.app.cli import main

ASSETS = Path(__file__).resolve().parents[1] / "assets"
CAMERA = ASSETS / "cameras" / "default_opencv.yaml"


def _err_line(capsys) -> str:
    """The one line a refused command printed on stderr."""
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1, err
    return err[0]


def _live_line() -> str:
    return json.dumps({"frame": 0, "t": 0.0, "name": "render#0", "ok": True, "timings_ms": {"detect": 1.0},
                       "robots": []}) + "\n"


# --- 1. no output overwrites a file that is not the command's own ------------------------------------------------

def test_live_out_refuses_a_calibration_file_and_leaves_it_intact(tmp_path, capsys):
    calib = tmp_path / "camera.yaml"
    shutil.copy(CAMERA, calib)
    before = calib.read_bytes()
    assert main(["live", "--source", "render", "--max-frames", "1", "--out", str(calib)]) == 2
    line = _err_line(capsys)
    assert line.startswith("fidtrack live: error: --out") and "camera calibration" in line and "--force" in line
    assert calib.read_bytes() == before


def test_live_out_refuses_an_earlier_live_result_and_says_why(tmp_path, capsys):
    out = tmp_path / "run.jsonl"
    out.write_text(_live_line() * 3)
    before = out.read_bytes()
    assert main(["live", "--source", "render", "--max-frames", "1", "--out", str(out)]) == 2
    line = _err_line(capsys)
    assert "`fidtrack live` result of an earlier run (3 frames)" in line and "does not resume" in line
    assert out.read_bytes() == before


def test_live_force_replaces_an_existing_file(tmp_path, capsys):
    out = tmp_path / "notes.txt"
    out.write_text("my notes\n")
    assert main(["live", "--source", "render", "--max-frames", "1", "--out", str(out), "--force"]) == 0
    recs = [json.loads(ln) for ln in out.read_text().splitlines()]
    assert len(recs) == 1 and recs[0]["frame"] == 0


def test_live_record_and_tum_refuse_other_files(tmp_path, capsys):
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    assert main(["live", "--source", "render", "--record", str(notes)]) == 2
    assert "a text file" in _err_line(capsys) and notes.read_text() == "my notes\n"
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "thesis.tex").write_text("x")
    assert main(["live", "--source", "render", "--tum", str(folder)]) == 2
    assert "thesis.tex" in _err_line(capsys) and (folder / "thesis.tex").read_text() == "x"


def test_detect_out_refuses_a_live_result_and_force_starts_afresh(tmp_path, capsys):
    import cv2
    import numpy as np

    img = tmp_path / "a.png"
    cv2.imwrite(str(img), np.full((48, 64), 255, np.uint8))
    out = tmp_path / "run.jsonl"
    out.write_text(_live_line())
    assert main(["detect", str(img), "--out", str(out)]) == 2
    assert "JSON-lines result of `fidtrack live`" in _err_line(capsys)
    assert out.read_text() == _live_line()
    assert main(["detect", str(img), "--out", str(out), "--force"]) == 0
    recs = [json.loads(ln) for ln in out.read_text().splitlines()]
    assert [r["image"] for r in recs] == [str(img)]


@pytest.mark.parametrize("argv", [["eval", "--count", "1"], ["track"], ["pra-curves"], ["render", "--count", "1"],
                                  ["demo"], ["sweep", str(ASSETS / "sweeps" / "family_study.yaml")]])
def test_folder_outputs_refuse_a_folder_of_other_files(tmp_path, capsys, argv):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "summary.json").write_text('{"mine": 1}')
    (folder / "thesis.tex").write_text("x")
    assert main(argv + ["--out", str(folder)]) == 2
    line = _err_line(capsys)
    assert "not `fidtrack" in line and "--force" in line
    assert sorted(p.name for p in folder.iterdir()) == ["summary.json", "thesis.tex"]
    assert (folder / "summary.json").read_text() == '{"mine": 1}'


def test_slam_out_refuses_a_folder_of_other_files(tmp_path, capsys):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "map.png").write_text("x")
    log = tmp_path / "x.log"
    log.write_text("")
    assert main(["slam", str(log), "--out", str(folder)]) == 2
    assert "map.png" in _err_line(capsys) and (folder / "map.png").read_text() == "x"


def test_markers_replaces_its_own_sheet_and_refuses_another_pdf(tmp_path, capsys):
    sheet = tmp_path / "sheet.pdf"
    assert main(["markers", "--out", str(sheet)]) == 0
    assert main(["markers", "--out", str(sheet)]) == 0  # its own sheet: written again
    other = tmp_path / "paper.pdf"
    other.write_bytes(b"%PDF-1.4\n% someone's paper\n")
    capsys.readouterr()
    assert main(["markers", "--out", str(other)]) == 2
    assert "a PDF document, not an output of `fidtrack markers`" in _err_line(capsys)
    assert other.read_bytes() == b"%PDF-1.4\n% someone's paper\n"


def test_calibrate_out_refuses_a_board_file(tmp_path, capsys):
    board_pdf = tmp_path / "board.pdf"
    assert main(["calibrate", "board", "--out", str(board_pdf)]) == 0
    board = tmp_path / "board.yaml"
    before = board.read_bytes()
    (tmp_path / "frames").mkdir()
    capsys.readouterr()
    assert main(["calibrate", "--source", str(tmp_path / "frames"), "--board", str(board), "--out", str(board)]) == 2
    assert "a calibration board file" in _err_line(capsys)
    assert board.read_bytes() == before


# --- 2. the command line -----------------------------------------------------------------------------------------

def _cli(*argv):
    return subprocess.run([sys.executable, "-m", "fidtrack.vision.app.cli", *argv], capture_output=True, text=True,
                          timeout=120)


def test_version_is_the_package_metadata():
    from importlib.metadata import version

    r = _cli("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"fidtrack {version('fidtrack')}"


def test_a_misspelt_option_names_the_command_and_the_closest_option(tmp_path):
    r = _cli("detect", str(tmp_path), "--famly", "tag36h11")
    last = r.stderr.strip().splitlines()[-1]
    assert r.returncode == 2 and r.stderr.startswith("usage: fidtrack detect")
    assert last.startswith("fidtrack detect: error: unknown option '--famly' (did you mean '--family'?)")


@pytest.mark.parametrize("argv, line", [
    (["calibrate", "bord"], "fidtrack calibrate: error: invalid action 'bord' (did you mean 'board'?); choose from "
                            "board, mount"),
    (["detct", "x.png"], "fidtrack: error: unknown command 'detct' (did you mean 'detect'?)"),
    (["calibrate", "--model", "pinhol"], "fidtrack calibrate: error: invalid --model 'pinhol' (did you mean "
                                         "'pinhole'?)"),
])
def test_a_misspelt_command_or_choice_says_what_was_given_and_the_closest(argv, line):
    r = _cli(*argv)
    last = r.stderr.strip().splitlines()[-1]
    assert r.returncode == 2 and last.startswith(line), last
    assert "argument action" not in r.stderr and "argument COMMAND" not in r.stderr


def _subparsers():
    from fidtrack.vision.app.cli import build_parser, subparsers

    return subparsers(build_parser())


def _options(sp):
    return [a for a in sp._actions if a.option_strings and a.dest != "help"]


def test_every_option_of_every_command_has_help():
    missing = [f"{name} {a.option_strings[-1]}" for name, sp in _subparsers().items() for a in _options(sp)
               if not (a.help or "").strip()]
    assert missing == []


def test_every_default_is_shown_in_the_help():
    """Each option's default (from the parser itself) appears in its entry of ``COMMAND --help``."""
    import argparse

    wrong = []
    for name, sp in _subparsers().items():
        text = " ".join(sp.format_help().split())
        fmt = sp._get_formatter()
        acts = [a for a in sp._actions if a.option_strings]
        starts = {id(a): text.index(" " + fmt._format_action_invocation(a) + " ") for a in acts}
        ends = sorted(starts.values()) + [len(text)]
        for a in acts:
            if a.default in (None, False, argparse.SUPPRESS) or a.dest == "help":
                continue
            s = starts[id(a)]
            entry = text[s: next(e for e in ends if e > s)]
            if f"default: {a.default}" not in entry and f"default {a.default}" not in entry:
                wrong.append(f"{name} {a.option_strings[-1]} (default {a.default!r}): {entry}")
    assert wrong == []


def test_calibrate_help_groups_board_calibration_and_mount_options():
    help_ = _cli("calibrate", "--help").stdout
    heads = [ln for ln in help_.splitlines() if ln and not ln.startswith(" ") and ln.endswith(":")]
    assert [h for h in heads if h.startswith(("board", "calibration", "mount"))] == [
        "board:", "calibration:", "mount (the board on the ground in front of the robot):"]
    board, calib, mount = (help_.index(h) for h in ("\nboard:", "\ncalibration:", "\nmount ("))
    assert board < help_.index("--squares", board) < calib < help_.index("--min-views", calib) < mount < \
        help_.index("--board-x", mount)


def test_ctrl_c_in_detect_says_how_many_are_done_and_a_rerun_resumes(tmp_path, monkeypatch, capsys):
    import cv2
    import numpy as np

    import fidtrack.vision.app.detect_run as detect_run

    for k in range(4):
        cv2.imwrite(str(tmp_path / f"im{k}.png"), np.full((48, 64), 255, np.uint8))
    real, calls = detect_run.process_image, []

    def interrupted_at_the_third(*a, **kw):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*a, **kw)

    monkeypatch.setattr(detect_run, "process_image", interrupted_at_the_third)
    out = tmp_path / "r.jsonl"
    assert main(["detect", str(tmp_path), "--out", str(out)]) == 130
    assert _err_line(capsys) == (f"fidtrack detect: interrupted; 2 image(s) done in {out}; rerun the same command "
                                 "to resume")
    monkeypatch.setattr(detect_run, "process_image", real)
    assert main(["detect", str(tmp_path), "--out", str(out)]) == 0
    assert "2 image(s) processed, 0 failed, 2 already in" in capsys.readouterr().err


# --- 4. a file of the wrong kind is named as what it is ----------------------------------------------------------

def _calib_refusal(tmp_path, capsys, calib) -> str:
    import cv2
    import numpy as np

    img = tmp_path / "a.png"
    cv2.imwrite(str(img), np.full((48, 64), 255, np.uint8))
    assert main(["detect", str(img), "--calib", str(calib)]) == 2
    return _err_line(capsys)


def test_calib_given_a_live_result_says_it_is_a_json_lines_result(tmp_path, capsys):
    pose = tmp_path / "pose.jsonl"
    pose.write_text(_live_line())
    line = _calib_refusal(tmp_path, capsys, pose)
    assert f"{pose} is a JSON-lines result of `fidtrack live`, not a camera calibration" in line
    assert "unknown key" not in line


def test_calib_given_a_board_file_says_it_is_a_board_file(tmp_path, capsys):
    assert main(["calibrate", "board", "--out", str(tmp_path / "board.pdf")]) == 0
    capsys.readouterr()
    line = _calib_refusal(tmp_path, capsys, tmp_path / "board.yaml")
    assert "is a calibration board file (from `fidtrack calibrate board`), not a camera calibration" in line
    assert "unknown key 'type'" not in line


def test_calib_given_a_structure_spec_says_so(tmp_path, capsys):
    line = _calib_refusal(tmp_path, capsys, ASSETS / "structures" / "truncated_octagon.yaml")
    assert "is a structure spec (YAML), not a camera calibration" in line


def test_a_mount_whose_last_row_is_not_0001_is_reported_as_that(tmp_path, capsys):
    text = CAMERA.read_text().split("T_B_C:")[0]
    bad = tmp_path / "camera.yaml"
    bad.write_text(text.rstrip("\n") + "\nT_B_C: !!opencv-matrix\n   rows: 4\n   cols: 4\n   dt: d\n   data: [ 0., 0., "
                   "1., 0.1, -1., 0., 0., 0., 0., -1., 0., 0.2, 0., 0., 0.5, 1. ]\n")
    line = _calib_refusal(tmp_path, capsys, bad)
    assert "T_B_C's last row is [0.0, 0.0, 0.5, 1.0], not [0, 0, 0, 1]" in line
    assert "orthonormal" not in line


# --- 5. paths and defaults ---------------------------------------------------------------------------------------

def test_slam_max_range_with_a_bag_is_refused_in_one_line(tmp_path, capsys):
    bag = tmp_path / "run.bag"
    assert main(["slam", str(bag), "--out", str(tmp_path / "o"), "--max-range", "30"]) == 2
    line = _err_line(capsys)
    assert line.startswith("fidtrack slam: error: --max-range is for CARMEN logs") and "range_max" in line
    assert not (tmp_path / "o").exists()


def test_slam_params_defaults_are_the_commands_defaults():
    import inspect

    from fidtrack.vision.app.slam_run import run_log
    from fidtrack.vision.slam.slam import SlamParams

    from fidtrack.vision.app.commands.slam_cmd import line_loop_options

    args = _subparsers()["slam"].parse_args(["x.log", "--out", "o"])
    fusion, refine, jc = line_loop_options(args)  # what the command runs the line loop with when none is given
    p = SlamParams()
    assert (p.fusion, p.refine, p.joint_compatibility) == (fusion, refine, jc)
    sig = inspect.signature(run_log).parameters
    assert (sig["fusion"].default, sig["backend"].default) == (fusion, args.backend)
    assert (fusion, refine, jc, args.backend) == ("ekf", False, False, "graph")
    from fidtrack.vision.slam.mapper import MapperParams

    assert (sig["frontend"].default, MapperParams().optimizer) == (args.frontend, args.optimizer) == ("scan", "gtsam")


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_detect_annotate_writes_each_image_under_its_own_name(tmp_path, capsys, jobs):
    import cv2
    import numpy as np

    white = np.full((48, 64), 255, np.uint8)
    for sub in ("real", "synth"):
        (tmp_path / "data" / sub).mkdir(parents=True)
        cv2.imwrite(str(tmp_path / "data" / sub / "test_image.png"), white)
    cv2.imwrite(str(tmp_path / "data" / "a.png"), white)
    cv2.imwrite(str(tmp_path / "data" / "a.jpg"), white)
    cv2.imwrite(str(tmp_path / "data" / "photo.jpg"), white)
    ann = tmp_path / "ann"
    assert main(["detect", str(tmp_path / "data"), "--recursive", "--annotate", str(ann), "--jobs", jobs,
                 "--out", str(tmp_path / "r.jsonl")]) == 0
    assert sorted(p.name for p in ann.iterdir()) == ["a.jpg.png", "a.png", "photo.png", "real__test_image.png",
                                                     "synth__test_image.png"]


# --- 3. calibration rough edges ----------------------------------------------------------------------------------

def _views_missing_the_bottom_row(n=12, size=(640, 480)):
    """Board views with 4 corners in each of the 3 x 3 regions but the bottom row (plain records)."""
    from types import SimpleNamespace

    import numpy as np

    W, H = size
    pts = [(W * (i + 0.5) / 3 + dx, H * (j + 0.5) / 3 + dy) for j in range(2) for i in range(3)
           for dx, dy in ((-5, -5), (5, -5), (5, 5), (-5, 5))]
    return [SimpleNamespace(corners=np.array(pts, float), name=f"v{k}") for k in range(n)]


def test_the_coverage_refusal_is_words_with_the_counts_and_the_minimum():
    from fidtrack.vision.camera.calibration import check_coverage
    from fidtrack.vision.errors import CalibrationViewsError

    with pytest.raises(CalibrationViewsError) as e:
        check_coverage(_views_missing_the_bottom_row(), (640, 480))
    msg = str(e.value)
    assert "leave the bottom-left, bottom, bottom-right of the image uncovered" in msg
    assert "those have bottom-left 0, bottom 0, bottom-right 0" in msg
    assert "12 distinct view(s) of the board in all (10 needed)" in msg
    assert "--allow-uncovered bottom-left,bottom,bottom-right" in msg
    assert "{" not in msg and "}" not in msg


def test_allow_uncovered_accepts_a_region_the_camera_cannot_see():
    from fidtrack.vision.camera.calibration import check_coverage
    from fidtrack.vision.errors import CalibrationViewsError

    check_coverage(_views_missing_the_bottom_row(), (640, 480), allow_uncovered=("bottom-left", "bottom",
                                                                               "bottom-right"))
    with pytest.raises(CalibrationViewsError, match="leave the bottom-right of the image uncovered"):
        check_coverage(_views_missing_the_bottom_row(), (640, 480), allow_uncovered=("bottom-left", "bottom"))


def _board(tmp_path, capsys):
    assert main(["calibrate", "board", "--out", str(tmp_path / "board.pdf")]) == 0
    capsys.readouterr()
    return tmp_path / "board.yaml"


def test_calibrate_refuses_an_unknown_region_name(tmp_path, capsys):
    board = _board(tmp_path, capsys)
    (tmp_path / "frames").mkdir()
    assert main(["calibrate", "--source", str(tmp_path / "frames"), "--board", str(board), "--out",
                 str(tmp_path / "cam.yaml"), "--allow-uncovered", "bottom,bottm"]) == 2
    line = _err_line(capsys)
    assert "unknown image region(s) 'bottm'; the regions are top-left, top, top-right" in line


def test_calibrate_on_a_missing_path_says_no_such_file_or_folder(tmp_path, capsys):
    board = _board(tmp_path, capsys)
    assert main(["calibrate", "--source", str(tmp_path / "nope"), "--board", str(board), "--out",
                 str(tmp_path / "cam.yaml")]) == 2
    assert _err_line(capsys) == f"fidtrack calibrate: error: --source {tmp_path / 'nope'}: no such file or folder"


def test_a_placeholder_mount_is_commented_and_named_truthfully(tmp_path, capsys):
    import cv2
    import numpy as np

    from fidtrack.vision.camera.files import load_camera, save_opencv_yaml, write_mount
    from fidtrack.vision.camera.model import CameraModel

    path = tmp_path / "camera.yaml"
    save_opencv_yaml(CameraModel.default(), path, rms=0.2, mount_placeholder=True)
    text = path.read_text()
    head = text[: text.index("T_B_C:")]
    assert "# T_B_C below is a PLACEHOLDER, not measured" in head and "`fidtrack calibrate mount`" in head
    assert np.allclose(load_camera(path).T_B_C, CameraModel.default().T_B_C)
    img = tmp_path / "a.png"
    cv2.imwrite(str(img), np.full((480, 640), 255, np.uint8))
    main(["detect", str(img), "--calib", str(path), "--structure", str(ASSETS / "structures" /
                                                                     "truncated_octagon.yaml")])
    err = capsys.readouterr().err
    assert "the calibration gives no T_B_C" not in err
    assert "the default mount, not a measured one: the calibration has no T_B_C or the placeholder" in err
    # the measured mount replaces the placeholder, and its comment goes with it
    T = np.array(CameraModel.default().T_B_C)
    T[2, 3] = 0.31
    write_mount(path, T)
    assert "PLACEHOLDER" not in path.read_text() and np.allclose(load_camera(path).T_B_C, T)


def test_the_residual_plot_keeps_its_title_in_the_figure_and_the_rms_off_the_colour_bar():
    import matplotlib

    matplotlib.use("Agg")
    import numpy as np

    from fidtrack.vision.app.calibrate_report import residual_figure

    rng = np.random.default_rng(0)
    uv = rng.uniform([0, 0], [640, 480], (200, 2))
    fig = residual_figure(uv, rng.normal(0, 0.2, (200, 2)), (640, 480), 0.173)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    fig_box = fig.bbox
    ax, cbar = fig.axes
    title = ax.title.get_window_extent(r)
    assert fig_box.x0 <= title.x0 and title.x1 <= fig_box.x1 and title.y1 <= fig_box.y1
    rms = next(t for t in ax.texts if t.get_text() == "RMS 0.173 px")
    box = rms.get_window_extent(r)
    assert not box.overlaps(cbar.get_window_extent(r)) and ax.bbox.contains(box.x0, box.y0)
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_a_pipe_or_device_as_output_is_written_not_read(tmp_path):
    """``--out /dev/stdout`` (or a named pipe) is no file to protect, and sniffing it must not read it."""
    from fidtrack.vision.app.commands.common import check_output_file
    from fidtrack.vision.io.kinds import sniff

    assert sniff("/dev/null").kind == "special"
    assert check_output_file("/dev/null", "--out", "live").kind == "special"


def test_ctrl_c_in_render_and_sweep_says_how_many_frames_are_done(tmp_path, monkeypatch, capsys):
    import fidtrack.vision.app.render_run as render_run
    import fidtrack.vision.app.sweep as sweep

    def render_two_then_interrupt(out, *a, **kw):
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "truth.jsonl").write_text(json.dumps({"image": "a.png"}) + "\n" +
                                              json.dumps({"image": "b.png"}) + "\n")
        raise KeyboardInterrupt

    monkeypatch.setattr(render_run, "render_to_dir", render_two_then_interrupt)
    out = tmp_path / "r"
    assert main(["render", "--out", str(out), "--count", "5"]) == 130
    assert _err_line(capsys) == (f"fidtrack render: interrupted; 2 frame(s) done in {out}; rerun the same "
                                 "command to resume")

    def sweep_three_then_interrupt(cfg, out, **kw):
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "frames.jsonl").write_text(json.dumps({"cell": "c1", "frames": [{}, {}, {}]}) + "\n")
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep, "run_sweep", sweep_three_then_interrupt)
    out = tmp_path / "s"
    assert main(["sweep", str(ASSETS / "sweeps" / "family_study.yaml"), "--out", str(out)]) == 130
    assert _err_line(capsys) == (f"fidtrack sweep: interrupted; 3 frame(s) done in {out}; rerun the same "
                                 "command to resume")
