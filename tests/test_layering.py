"""The layering rules of docs/layout.md, read from the source with ``ast`` (every import, also those inside
functions): which package may import which, and no import cycle between modules.

Modules are named here by the repository's folders (``vision.pose.lowe``); installed, they are
``fidtrack.vision.pose.lowe``, and every import of fidtrack's own code must say so. A violation names the
file, the line and the import. Each rule is tested on a planted violation.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("markers", "render", "vision", "assets")
OURS = ("vision", "markers", "render", "assets")

#: what each library part of vision may import of vision (besides itself, vision.errors, vision.config,
#: vision.io and markers); the direction of the data flow: geometry <- camera <- detect <- pose <- track,
#: estimation2d and slam beside; results and pipeline over them all. Every module directly in vision/ and
#: every subpackage of it has an entry (or is vision.app).
LIBRARY = {
    "vision.geometry": set(),
    "vision.camera": {"vision.geometry"},
    "vision.detect": {"vision.geometry", "vision.camera"},
    "vision.estimation2d": {"vision.geometry"},
    "vision.pose": {"vision.geometry", "vision.camera", "vision.detect", "vision.estimation2d"},
    "vision.track": {"vision.geometry", "vision.estimation2d"},
    "vision.slam": {"vision.geometry", "vision.estimation2d"},
    "vision.formation": {"vision.geometry", "vision.track"},  # the formation: model, graph, control, simulation
    "vision.results": {"vision.geometry", "vision.camera", "vision.detect", "vision.pose", "vision.track",
                       "vision.estimation2d"},
    "vision.pipeline": {"vision.geometry", "vision.camera", "vision.detect", "vision.pose", "vision.track",
                        "vision.estimation2d", "vision.results"},
    "vision.errors": set(),
    "vision.config": set(),
    "vision.io": set(),
    "vision": {"vision.camera"},  # the package face (vision/__init__.py)
}
#: importable by every part of the package; each imports nothing of fidtrack but what is listed
LEAVES = {"vision.errors": set(), "vision.config": {"vision.errors"},
          "vision.io": {"vision.errors", "vision.config"}}
#: never imported by the library (vision outside vision.app): the synthetic sensors, plotting, progress bars,
#: the application
NOT_IN_LIBRARY = ("render", "matplotlib", "tqdm", "vision.app", "csv")
GL = ("pyrender", "OpenGL", "pyglet")
RENDER_MAY_IMPORT = ("markers", "render", "vision.geometry", "vision.camera", "vision.errors", "vision.io")
#: the third-party packages vision.io may import (besides the standard library)
IO_THIRD_PARTY = ("numpy", "cv2", "yaml", "rosbags")
#: inside the application: the command line (cli, commands) -> the runners (the rest of vision.app) -> the library
APP_COMMANDS = ("vision.app.cli", "vision.app.commands")


def module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _repo_name(name: str) -> str:
    """An installed module name (``fidtrack.vision.pose``) as the repository's folder path (``vision.pose``)."""
    return name[len("fidtrack."):] if name.startswith("fidtrack.") else name


def _imports_as_written(root: Path, path: Path, mods: set | None = None):
    """``(line, imported module, relative)`` for every import in the file, relative imports resolved to the
    repository's names. ``from pkg import name`` names the module ``pkg.name`` when that is a module of the
    tree (``mods``, repository names), else ``pkg``."""
    mod = module_name(root, path)
    pkg = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name, False
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = pkg.split(".")[: len(pkg.split(".")) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            subs = [f"{base}.{a.name}" for a in node.names]
            subs = [n for n in subs if mods is not None and _repo_name(n) in mods]
            if len(subs) < len(node.names):  # a name that is not a module: imported from the module base
                yield node.lineno, base, bool(node.level)
            for n in subs:
                yield node.lineno, n, bool(node.level)


def imports(root: Path, path: Path, mods: set | None = None):
    """``(line, imported module)`` for every import in the file, named by the repository's folders
    (``fidtrack.vision.pose`` -> ``vision.pose``); relative imports resolved."""
    for line, name, _ in _imports_as_written(root, path, mods):
        yield line, _repo_name(name)


def modules(root: Path) -> set[str]:
    """Every module and package of the tree, by repository name."""
    return {module_name(root, p) for p in sources(root)}


def sources(root: Path):
    for pkg in PACKAGES:
        if (root / pkg).is_dir():
            yield from sorted((root / pkg).rglob("*.py"))


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def _library_part(mod: str) -> str | None:
    """The LIBRARY key a vision module belongs to (None for vision.app and for a module of no entry)."""
    if _within(mod, "vision.app"):
        return None
    for key in sorted(LIBRARY, key=len, reverse=True):
        if key != "vision" and _within(mod, key):
            return key
    return "vision" if mod == "vision" else None


def unlisted(root: Path) -> list[str]:
    """Modules directly in vision/ and subpackages of vision that have no entry in the rules."""
    out = []
    for p in sorted((root / "vision").iterdir()):
        name = f"vision.{p.stem}" if p.suffix == ".py" else f"vision.{p.name}"
        if (p.suffix == ".py" and p.name != "__init__.py") or (p.is_dir() and (p / "__init__.py").exists()):
            if name != "vision.app" and name not in LIBRARY:
                out.append(f"{p.relative_to(root)}: {name} has no entry in the layering rules (LIBRARY)")
    return out


def violations(root: Path) -> list[str]:
    """Every import that breaks a layering rule, as ``file:line: module imports X (rule)``."""
    out = unlisted(root) + bare_imports(root)
    mods = modules(root)
    for path in sources(root):
        mod = module_name(root, path)
        rel = path.relative_to(root)
        flagged = set()
        for line, written, relative in _imports_as_written(root, path, mods):
            name = _repo_name(written)
            if line in flagged:
                continue  # one violation per import statement
            n_before = len(out)
            where = f"{rel}:{line}: {mod} imports {name}"
            top = name.split(".")[0]
            if not relative and top in OURS and not written.startswith("fidtrack."):
                out.append(f"{where} (fidtrack's own code is imported as fidtrack.{name}: a bare {top!r} is not "
                           "installed)")
                continue
            if top in GL and not _within(mod, "render"):
                out.append(f"{where} (only render/ imports pyrender or OpenGL)")
            if _within(mod, "markers") and top in ("vision", "render") and not _within(name, "vision.errors"):
                out.append(f"{where} (markers imports nothing of vision or render but vision.errors)")
            if _within(mod, "render") and top in ("vision",) and not any(_within(name, p) for p in RENDER_MAY_IMPORT):
                out.append(f"{where} (render imports only markers, vision.geometry, vision.camera, vision.io and "
                           "vision.errors)")
            if _within(mod, "vision.io") and top not in OURS and top not in IO_THIRD_PARTY \
                    and top not in sys.stdlib_module_names:
                out.append(f"{where} (vision.io imports only the standard library, "
                           f"{', '.join(IO_THIRD_PARTY)} and fidtrack's leaves)")
            leaf = next((k for k in LEAVES if _within(mod, k)), None)
            if leaf and top in OURS and not _within(name, leaf) and not any(_within(name, k) for k in LEAVES[leaf]):
                out.append(f"{where} ({leaf} imports nothing of fidtrack but "
                           f"{', '.join(sorted(LEAVES[leaf])) or 'nothing'}: every part imports it)")
                continue
            if _within(mod, "vision.app") and not any(_within(mod, c) for c in APP_COMMANDS) \
                    and any(_within(name, c) for c in APP_COMMANDS):
                out.append(f"{where} (a runner of vision.app never imports the command line: commands -> runners "
                           "-> library)")
            if _within(mod, "vision") and not _within(mod, "vision.app"):
                bad = next((b for b in NOT_IN_LIBRARY if _within(name, b)), None)
                if bad:
                    out.append(f"{where} (the library never imports {bad}: only vision.app does)")
                    continue
                if top != "vision" or any(_within(name, k) for k in LEAVES):
                    continue
                part, target = _library_part(mod), _library_part(name)
                if part is None or target is None or target == part or target in LIBRARY[part]:
                    continue
                out.append(f"{where} ({part} may import only "
                           f"{', '.join(sorted(LIBRARY[part])) or 'nothing'} of vision)")
            if len(out) > n_before:
                flagged.add(line)
    return out


def bare_imports(root: Path) -> list[str]:
    """Absolute imports of fidtrack's code by a bare folder name (``import vision``) in tests/ and bench/: once
    installed they fail, and from the repository's root they import a second copy of the package."""
    out = []
    for folder in ("tests", "bench"):
        for path in sorted((root / folder).rglob("*.py")) if (root / folder).is_dir() else []:
            for line, written, relative in _imports_as_written(root, path):
                if not relative and written.split(".")[0] in OURS:
                    out.append(f"{path.relative_to(root)}:{line}: imports {written} (fidtrack's own code is "
                               f"imported as fidtrack.{written})")
    return out


def cycles(root: Path) -> list[list[str]]:
    """Import cycles between modules (strongly connected components of more than one module)."""
    mods = {module_name(root, p): p for p in sources(root)}

    def edge(m, n):  # a package's __init__ re-exporting its own submodules (the package face) is no cycle
        return n in mods and n != m and not (mods[m].name == "__init__.py" and _within(n, m))

    graph = {m: sorted({n for _, n in imports(root, p, set(mods)) if edge(m, n)}) for m, p in mods.items()}
    index, low, stack, on, comps, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for m in graph:
        if m not in index:
            visit(m)
    return comps


def test_layering_rules_hold():
    found = violations(ROOT)
    assert not found, "layering violations:\n" + "\n".join(found)


def test_no_import_cycles():
    found = cycles(ROOT)
    assert not found, "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


def _plant(tmp_path, files: dict) -> Path:
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir(exist_ok=True)
        (tmp_path / pkg / "__init__.py").touch()
    for sub in {Path(rel).parts[1] for rel in files if rel.startswith("vision/") and len(Path(rel).parts) > 2}:
        (tmp_path / "vision" / sub / "__init__.py").touch()
    return tmp_path


@pytest.mark.parametrize("files, needle", [
    ({"vision/geometry/bad.py": "def f():\n    from fidtrack.render.renderer import SceneRenderer\n"},
     "vision.geometry.bad imports render.renderer"),
    ({"vision/pose/bad.py": "import matplotlib.pyplot as plt\n"}, "vision.pose.bad imports matplotlib.pyplot"),
    ({"vision/detect/bad.py": "from fidtrack.vision.track.filters import make_filter\n"},
     "vision.detect.bad imports vision.track.filters"),
    ({"render/bad.py": "from fidtrack.vision.pose.robot import solve_robot\n"}, "render.bad imports vision.pose.robot"),
    ({"markers/bad.py": "from ..vision import camera\n"}, "markers.bad imports vision"),
    ({"vision/camera/bad.py": "import pyrender\n"}, "vision.camera.bad imports pyrender"),
    ({"vision/track/bad.py": "from fidtrack.vision.app.jsonl import JsonlWriter\n"},
     "vision.track.bad imports vision.app.jsonl"),
    # the rules issue 26 added
    ({"vision/detect/bad.py": "from vision.camera.model import CameraModel\n"},
     "vision.detect.bad imports vision.camera.model (fidtrack's own code is imported as fidtrack."),
    ({"vision/app/live2.py": "from fidtrack.vision.app.commands.common import load_camera_arg\n"},
     "vision.app.live2 imports vision.app.commands.common (a runner of vision.app never imports the command line"),
    ({"vision/app/x.py": "from fidtrack.vision.app.cli import main\n"}, "vision.app.x imports vision.app.cli (a runner"),
    ({"vision/newstage.py": "import numpy\n"}, "vision.newstage has no entry in the layering rules"),
    ({"vision/newpkg/a.py": "import numpy\n"}, "vision.newpkg has no entry in the layering rules"),
    ({"vision/io/bad.py": "from fidtrack.vision.camera.model import CameraModel\n"},
     "vision.io.bad imports vision.camera.model (vision.io imports nothing of fidtrack but"),
    ({"vision/config.py": "from fidtrack.vision.geometry.so3 import exp_so3\n"},
     "vision.config imports vision.geometry.so3 (vision.config imports nothing of fidtrack but"),
    ({"markers/bad.py": "from fidtrack.vision.camera.model import CameraModel\n"},
     "markers.bad imports vision.camera.model (markers imports nothing of vision or render but vision.errors)"),
    ({"vision/pipeline.py": "from fidtrack.vision.app.live import run_live\n"},
     "vision.pipeline imports vision.app.live (the library never imports vision.app"),
    ({"vision/results.py": "from fidtrack.vision.pipeline import Pipeline\n"},
     "vision.results imports vision.pipeline (vision.results may import only"),
    ({"vision/io/bad.py": "import scipy.linalg\n"}, "vision.io.bad imports scipy.linalg (vision.io imports only the"),
    ({"tests/test_bad.py": "from vision.pose.lowe import lowe\n"},
     "tests/test_bad.py:1: imports vision.pose.lowe (fidtrack's own code is imported as fidtrack."),
    ({"bench/bad.py": "import markers.registry\n"}, "bench/bad.py:1: imports markers.registry"),
    ({"vision/detect/bad.py": "from fidtrack.vision import geometry, track\n",
      "vision/track/__init__.py": "", "vision/geometry/__init__.py": ""},
     "vision.detect.bad imports vision.track (vision.detect may import only"),
])
def test_the_checker_names_a_planted_violation(tmp_path, files, needle):
    found = violations(_plant(tmp_path, files))
    assert any(needle in v for v in found), found
    assert all(":" in v for v in found)


def test_the_checker_finds_a_planted_cycle(tmp_path):
    root = _plant(tmp_path, {"vision/pose/a.py": "from fidtrack.vision.pose import b\n",
                             "vision/pose/b.py": "def f():\n    from fidtrack.vision.pose.a import g\n",
                             "vision/pose/__init__.py": "", "vision/pose/c.py": "import fidtrack.vision.pose.a\n"})
    assert cycles(root) == [["vision.pose.a", "vision.pose.b"]]


def test_the_checker_passes_a_clean_tree(tmp_path):
    root = _plant(tmp_path, {"vision/pose/a.py": "from fidtrack.vision.geometry.so3 import exp_so3\nimport numpy\n",
                             "vision/geometry/so3.py": "import math\n",
                             "vision/track/t.py": "from fidtrack.vision import io, geometry\n",
                             "vision/io/__init__.py": "", "vision/io/images.py": "import numpy, cv2, json\n",
                             "tests/test_x.py": "from fidtrack.vision.pose.a import f\n",
                             "vision/app/x.py": "import matplotlib\nfrom fidtrack.render.renderer import SceneRenderer\n",
                             "vision/app/commands/c.py": "from fidtrack.vision.app.live import run_live\n",
                             "vision/detect/d.py": "from fidtrack.vision.io.images import load_image\n",
                             "markers/m.py": "from fidtrack.vision.errors import SpecError\nfrom .n import x\n",
                             "render/r.py": "from fidtrack.vision.camera.model import CameraModel\nimport pyrender\n"})
    assert violations(root) == [] and cycles(root) == []


def _imports(path: Path) -> set[str]:
    mods = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            mods |= {_repo_name(a.name) for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            mods.add(_repo_name(node.module))
    return mods


def test_slam_io_and_the_laser_import_only_their_short_lists():
    """vision/slam reads no file: numpy/scipy/cv2 (the likelihood field)/numba (the matcher's kernels)/gtsam (the
    pose graph), vision.geometry, vision.estimation2d, vision.errors and the laser
    records of vision.io.scans (and itself, relatively); vision/io imports only the standard library, numpy,
    cv2, yaml, rosbags, vision.errors, vision.config and itself; render/laser.py imports numpy,
    vision.geometry and markers only."""
    ok = ("numpy", "scipy", "cv2", "numba", "gtsam", "vision.geometry", "vision.estimation2d", "vision.errors",
          "vision.io.scans")
    std = {"__future__", "math", "dataclasses", "pathlib", "collections"}
    for f in (ROOT / "vision" / "slam").glob("*.py"):
        bad = {m for m in _imports(f) if m not in std and not m.startswith(ok)}
        assert not bad, f"{f.name} imports {bad}"
    io_ok = ("vision.errors", "vision.config", "vision.io", "numpy", "cv2", "yaml", "rosbags")
    io_std = std | {"os", "re", "sys", "json", "io", "struct", "zlib", "typing"}
    for f in (ROOT / "vision" / "io").glob("*.py"):
        bad = {m for m in _imports(f) if m not in io_std and not m.startswith(io_ok)}
        assert not bad, f"io/{f.name} imports {bad}"
    bad = {m for m in _imports(ROOT / "render" / "laser.py")
           if m not in std and not m.startswith(("numpy", "vision.geometry", "markers"))}
    assert not bad
