"""The command line: thin commands, exit codes, resumable output, no GL at start-up."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from fidtrack.vision.app.cli import main

GL_MODULES = ("pyrender", "OpenGL", "pyglet")


def _imports_gl(code: str) -> list[str]:
    probe = code + "\nimport sys, json\nprint(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in %r)))" % (
        GL_MODULES,)
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_vision_never_imports_gl():
    assert _imports_gl("import fidtrack.vision, fidtrack.vision.app.cli, fidtrack.vision.camera.model, "
                       "fidtrack.vision.camera.files, fidtrack.vision.io.calibration, fidtrack.vision.detect.refine, "
                       "fidtrack.markers") == []


@pytest.mark.parametrize("argv", [["--help"], ["render", "--help"], ["markers", "--help"], ["detect", "--help"]])
def test_help_never_imports_gl(argv):
    code = ("from fidtrack.vision.app.cli import main\n"
            f"try:\n    main({argv!r})\nexcept SystemExit:\n    pass\n")
    assert _imports_gl(code) == []


def test_render_writes_images_and_truth_and_resumes(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["render", "--out", str(out), "--count", "3", "--scenes", "random", "--seed", "4"]) == 0
    lines = (out / "truth.jsonl").read_text().splitlines()
    assert len(lines) == 3
    recs = [json.loads(l) for l in lines]
    for rec in recs:
        assert (out / rec["image"]).is_file() and rec["ok"] is True
        assert {"robots", "markers", "K", "T_B_C"} <= set(rec)
        for rb in rec["robots"]:
            assert {"robot_id", "T_cam_robot", "planar", "faces"} <= set(rb)
            assert set(rb["planar"]) == {"e12", "alpha12", "theta12"}
    # a run killed mid-line: the torn line is dropped and that frame rendered again, nothing duplicated
    (out / "truth.jsonl").write_text("\n".join(lines[:2]) + "\n" + lines[2][: len(lines[2]) // 2])
    assert main(["render", "--out", str(out), "--count", "3", "--scenes", "random", "--seed", "4"]) == 0
    again = (out / "truth.jsonl").read_text().splitlines()
    assert [json.loads(l)["image"] for l in again] == [r["image"] for r in recs]
    assert json.loads(again[2]) == recs[2]
    capsys.readouterr()
    assert main(["render", "--out", str(out), "--count", "3", "--scenes", "random", "--seed", "4"]) == 0
    assert "0 frame(s) (3 already there)" in capsys.readouterr().out
    # other settings into the same folder are refused, not mixed
    assert main(["render", "--out", str(out), "--count", "3", "--scenes", "random", "--seed", "5"]) == 2
    assert "other settings" in capsys.readouterr().err


def test_render_size_and_camera_options(tmp_path):
    out = tmp_path / "big"
    assert main(["render", "--out", str(out), "--count", "1", "--width", "1280", "--height", "960",
                 "--noise", "2", "--blur", "0.5"]) == 0
    rec = json.loads((out / "truth.jsonl").read_text())
    assert rec["width"] == 1280 and rec["K"][0][0] == pytest.approx(1000.0) and rec["K"][0][2] == pytest.approx(639.5)


@pytest.mark.parametrize("argv, msg", [
    (["render", "--out", "X", "--scenes", "nope"], "unknown scene set"),
    (["render", "--out", "X", "--width", "100"], "both --width and --height"),
    (["render", "--out", "X", "--width", "100", "--height", "100"], "aspect ratio"),
    (["render", "--out", "X", "--structure", "/nonexistent.yaml"], "cannot read structure spec"),
    (["render", "--out", "X", "--camera", "/nonexistent.yaml"], "cannot read calibration|does not exist"),
    (["render", "--out", "X", "--noise", "-1"], "noise_sigma"),
    (["markers", "--out", "sheet.png"], "svg or .pdf"),
])
def test_bad_arguments_exit_2_with_a_message(tmp_path, monkeypatch, capsys, argv, msg):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert msg.split("|")[0] in err or any(m in err for m in msg.split("|"))
    assert "Traceback" not in err


def test_markers_command_writes_sheet(tmp_path, capsys):
    assert main(["markers", "--out", str(tmp_path / "s.svg")]) == 0
    assert (tmp_path / "s.svg").read_text().startswith("<?xml")
    assert "print at 100 %" in capsys.readouterr().out


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "fidtrack.vision.app.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "render" in out.stdout and "demo" in out.stdout


def test_an_unwritable_output_is_one_line_and_exit_2(tmp_path, capsys):
    """A path the command cannot write is the package's one line naming it, not a traceback."""
    bad = tmp_path / "missing-folder" / "sheet.pdf"
    assert main(["markers", "--out", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fidtrack markers: error:") and str(bad) in err[0]


def test_each_command_loads_what_it_uses():
    """Lazy imports: ``fidtrack --help`` and ``markers --help`` load neither OpenCV, numba nor SciPy (0.93 s
    against 1.9-2.1 s for --help when cv2 came first, at load 30), ``import fidtrack.vision.errors`` not even
    numpy; ``from fidtrack.vision import CameraModel`` still works."""
    code = ("import sys\n"
            "import fidtrack.vision.errors\n"
            "assert 'numpy' not in sys.modules and 'cv2' not in sys.modules, 'errors'\n"
            "from fidtrack.vision.app.cli import main\n"
            "for argv in (['--help'], ['markers', '--help']):\n"
            "    try:\n"
            "        main(argv)\n"
            "    except SystemExit as e:\n"
            "        assert e.code == 0\n"
            "heavy = [m for m in ('cv2', 'numba', 'scipy') if m in sys.modules]\n"
            "assert not heavy, heavy\n"
            "from fidtrack.vision import CameraModel\n"
            "assert CameraModel.default().width > 0\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
