"""What ``pip install fidtrack`` puts into an environment: the one import name ``fidtrack`` and nothing else.

The repository's folders (``vision/``, ``markers/``, ``render/``, ``assets/``) are installed as
``fidtrack.vision`` and so on (pyproject.toml, ``[tool.setuptools]``). A wheel is built from the repository
(no build isolation, so no network: the test extra brings setuptools) and checked: its top-level entries,
that it carries every source file and data file of those folders, and that, installed alone (unpacked and
put on the path of an interpreter started without site initialisation, so this checkout's editable install
is not seen), ``import fidtrack...`` works and ``import vision``, ``import render`` and ``import markers``
fail.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"vision": "fidtrack/vision", "markers": "fidtrack/markers", "render": "fidtrack/render",
           "assets": "fidtrack/assets"}


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    build = tmp_path_factory.mktemp("build")
    env = {**os.environ, "PIP_NO_INDEX": "1", "PIP_DISABLE_PIP_VERSION_CHECK": "1"}
    # a copy of what the build reads, so its own folders (build/, *.egg-info) never land in the checkout
    src = build / "src"
    for folder in FOLDERS:
        shutil.copytree(ROOT / folder, src / folder, ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    p = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                        str(out), str(src)], capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    (whl,) = out.glob("fidtrack-*.whl")
    return whl


def test_the_wheel_has_one_top_level_name(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"fidtrack"}, tops
    info = next(n for n in names if n.endswith(".dist-info/top_level.txt"))
    assert zipfile.ZipFile(wheel).read(info).decode().split() == ["fidtrack"]
    entry = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
    assert "fidtrack = fidtrack.vision.app.cli:main" in zipfile.ZipFile(wheel).read(entry).decode()


def test_the_wheel_carries_every_source_and_data_file(wheel):
    """A folder missing from pyproject's package list would be left out of the wheel in silence."""
    names = set(zipfile.ZipFile(wheel).namelist())
    want = set()
    for folder, pkg in FOLDERS.items():
        for p in (ROOT / folder).rglob("*"):
            if p.suffix in (".py", ".yaml", ".json", ".html", ".js", ".css") and "__pycache__" not in p.parts:
                want.add(f"{pkg}/{p.relative_to(ROOT / folder).as_posix()}")
    missing = sorted(want - names)
    assert not missing, f"not in the wheel (add the folder to [tool.setuptools] packages): {missing}"


def _run_installed(unpacked: Path, code: str) -> subprocess.CompletedProcess:
    """``code`` in an interpreter that sees the unpacked wheel and this environment's third-party packages,
    but neither this checkout nor its editable install (``-S``: no site, so no .pth files)."""
    paths = [str(unpacked), sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(paths))
    return subprocess.run([sys.executable, "-S", "-c", code], capture_output=True, text=True, env=env,
                          cwd=unpacked, timeout=120)


def test_installed_alone_fidtrack_imports_and_the_folder_names_do_not(wheel, tmp_path):
    unpacked = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(unpacked)
    p = _run_installed(unpacked, "import fidtrack.vision.pipeline, fidtrack.markers.registry, fidtrack.assets\n"
                                 "print(fidtrack.vision.pipeline.__file__)\n"
                                 "from fidtrack.assets import DEFAULT_STRUCTURE\n"
                                 "from fidtrack.markers.structure import load_structure\n"
                                 "print(load_structure(DEFAULT_STRUCTURE).sides)")
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.splitlines()[0].startswith(str(unpacked)) and p.stdout.splitlines()[1] == "8"
    for name in ("vision", "render", "markers", "assets"):
        q = _run_installed(unpacked, f"import {name}")
        assert q.returncode != 0 and "ModuleNotFoundError" in q.stderr, (name, q.stderr[-500:])
    h = _run_installed(unpacked, "import sys; from fidtrack.vision.app.cli import main; sys.exit(main(['--help']))")
    assert h.returncode == 0 and "demo" in h.stdout
