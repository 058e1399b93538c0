"""The compiled kernels (numba) made ready before a timed loop, and said so when they have to be compiled.

fidtrack's inner loops are numba kernels (:mod:`fidtrack.vision.detect.refine_kernel`,
:mod:`fidtrack.vision.detect.verify_kernel`, :mod:`fidtrack.vision.estimation2d.wls_kernel`), compiled on their
first call and cached on disk (``cache=True``): the first run after an install (or a change of their source)
compiles them, which takes tens of seconds; every later run loads them from the cache in well under a second.
:func:`warm_up` runs each kernel once on tiny inputs of the types the pipeline gives them (grey ``uint8``
frames, ``float32`` crops, float64 features), so the compile or the cache load happens before a command's
progress bar starts and outside every recorded time, and prints one line on stderr first when a compile is
due.

A short command need not wait for the compile: ``warm_up(background=True)`` (``fidtrack detect``) starts the
compile in a separate process that fills the cache (:func:`build_in_background`, ``python -m
fidtrack.vision.app.warmup``), says so in one line on stderr, and runs this process on the kernels' interpreted
versions (numba's ``DISABLE_JIT``: the same Python source, the same results, ~270 ms instead of ~0.5 ms of
refinement per photo); :func:`refresh` swaps the compiled kernels in as soon as the build has finished. The
run's timings then carry ``kernels: "interpreted"`` (:func:`kernel_mode`), so no timing of an interpreted
run passes for a compiled one.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

#: the kernels called from Python (module, function), by use: the ones whose cache says whether a compile is
#: due for a warm-up of that use (detection alone, with the WLS solver, the scan matcher of fidtrack slam)
DETECT_KERNELS = (("fidtrack.vision.detect.refine_kernel", "refine_kernel_status"),
                  ("fidtrack.vision.detect.verify_kernel", "verify_kernel"))
WLS_KERNELS = (("fidtrack.vision.estimation2d.wls_kernel", "solve"),
               ("fidtrack.vision.estimation2d.wls_kernel", "stationary"))
SLAM_KERNELS = (("fidtrack.vision.slam.scanmatch", "_coarse_scores"),
                ("fidtrack.vision.slam.scanmatch", "_branch_and_bound"))
KERNELS = DETECT_KERNELS + WLS_KERNELS + SLAM_KERNELS

#: about how long the compile takes, in seconds (51 s on a 2-core machine: ``NUMBA_CACHE_DIR=$(mktemp -d) python -c
#: "from fidtrack.vision.app.warmup import warm_up; print(warm_up())"`` prints it)
COMPILE_S = 50

#: the modules holding the kernels, in the order they must be (re)loaded (verify_kernel imports refine_kernel's)
KERNEL_MODULES = ("fidtrack.vision.detect.refine_kernel", "fidtrack.vision.detect.verify_kernel",
                  "fidtrack.vision.estimation2d.wls_kernel")

#: the line of a background build, printed once (``{pid}``, ``{log}`` filled in)
BACKGROUND_MESSAGE = ("building the compiled kernels in the background (once, ~{s} s; pid {pid}, log {log}); "
                      "until it is done this run uses their interpreted versions: same results, slower")

_READY = False
_WLS_READY = False
_INTERPRETED = False
_BUILD_FAILED = False
_BUILDER: subprocess.Popen | None = None


def _kernels(wls: bool = True, slam: bool = False) -> tuple:
    """The kernels a warm-up of that use runs."""
    return DETECT_KERNELS + (WLS_KERNELS if wls else ()) + (SLAM_KERNELS if slam else ())


def compiled_kernels_cached(kernels=None) -> bool:
    """Whether numba's on-disk cache holds every kernel of ``kernels`` (default: detection and WLS, what
    ``detect``, ``live`` and ``track`` run) for its current source (False when numba's cache cannot be read:
    the warm-up then announces a compile that may turn out to be a load)."""
    import importlib

    try:
        for mod, name in (_kernels() if kernels is None else kernels):
            disp = getattr(importlib.import_module(mod), name)
            if not disp._cache._cache_file._load_index():  # {} when absent or stale (its source changed)
                return False
        return True
    except Exception:  # noqa: BLE001 - numba's private cache layout; on any doubt, say a compile may come
        return False


def kernel_mode() -> str:
    """``"compiled"``, or ``"interpreted"`` while this process runs the kernels' Python source (a background
    build under way)."""
    return "interpreted" if _INTERPRETED else "compiled"


def _reload_kernels(disable_jit: bool) -> None:
    """The kernel modules re-imported with numba's JIT off (their plain Python functions) or on (dispatchers,
    loaded from the cache); their users read them at call time (``refine.py``, ``verify.py`` import inside the
    call, ``wls.py`` holds the module)."""
    from numba.core import config

    config.DISABLE_JIT = bool(disable_jit)  # read by @njit when a module is (re)executed
    for mod in KERNEL_MODULES:
        m = sys.modules.get(mod)
        importlib.reload(m) if m is not None else importlib.import_module(mod)


def _lock_path() -> Path:
    """The file that says a background build runs (one per cache folder and Python), in the temp folder."""
    import hashlib

    key = os.environ.get("NUMBA_CACHE_DIR") or str(Path(__file__).resolve().parents[2])
    h = hashlib.sha1(f"{key}|{sys.executable}".encode()).hexdigest()[:12]
    return Path(tempfile.gettempdir()) / f"fidtrack-kernels-{h}.lock"


def build_in_background(file=None) -> subprocess.Popen | None:
    """Start ``python -m fidtrack.vision.app.warmup`` (the compile into numba's cache) as a process of its own
    session (it outlives this command) and say so on ``file``; None when another build holds the lock
    (a build younger than 10 minutes), which is said too."""
    global _BUILDER
    lock = _lock_path()
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        if time.time() - lock.stat().st_mtime < 600:
            print("a background build of the compiled kernels is under way (lock " + str(lock) + "); this run "
                  "uses their interpreted versions: same results, slower", file=file or sys.stderr, flush=True)
            return None
        lock.unlink(missing_ok=True)  # a build that died: take over
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    log = lock.with_suffix(".log")
    with open(log, "w") as fh:
        _BUILDER = subprocess.Popen([sys.executable, "-m", "fidtrack.vision.app.warmup", "--lock", str(lock)],
                                    stdin=subprocess.DEVNULL, stdout=fh, stderr=subprocess.STDOUT,
                                    start_new_session=True)
    os.write(fd, str(_BUILDER.pid).encode())
    os.close(fd)
    print(BACKGROUND_MESSAGE.format(s=COMPILE_S, pid=_BUILDER.pid, log=log), file=file or sys.stderr, flush=True)
    return _BUILDER


def refresh() -> bool:
    """While interpreted: the compiled kernels swapped in once the cache holds them (the background build
    finished); True when this process runs compiled kernels. Cheap (a poll) while the build runs."""
    global _INTERPRETED, _BUILDER, _BUILD_FAILED
    if not _INTERPRETED:
        return True
    if _BUILD_FAILED:
        return False
    if _BUILDER is not None and _BUILDER.poll() is None:
        return False
    if _BUILDER is None and _lock_path().exists():
        return False
    _BUILDER = None
    _reload_kernels(False)
    if compiled_kernels_cached():
        _INTERPRETED = False
        _run_kernels("tag36h11")  # load each from the cache now, not in an image's time
        return True
    _reload_kernels(True)  # the build failed (its log says why): stay interpreted, and say so once
    _BUILD_FAILED = True
    print(f"the background build of the compiled kernels failed (log {_lock_path().with_suffix('.log')}); this "
          "run stays on their interpreted versions", file=sys.stderr, flush=True)
    return False


def _square_image() -> tuple[np.ndarray, np.ndarray]:
    """A 64 x 64 grey frame with one dark 32 px square on white, and the square's corners (1, 4, 2)."""
    img = np.full((64, 64), 230, np.uint8)
    img[16:48, 16:48] = 20
    return img, np.array([[[15.5, 15.5], [47.5, 15.5], [47.5, 47.5], [15.5, 47.5]]])


def _run_kernels(family: str, wls: bool = True) -> None:
    from fidtrack.vision.detect.refine import refine_quads
    from fidtrack.vision.detect.verify import verify_quads
    from fidtrack.vision.estimation2d.wls import Features, wls_pose
    from fidtrack.vision.errors import FidtrackError

    img, quad = _square_image()
    crop = np.zeros((80, 80), np.uint8)
    crop[8:72, 8:72] = img
    for gray in (img, crop[8:72, 8:72]):  # a whole frame (uint8) and a region of interest (a view: float32)
        refined = refine_quads(gray, quad, cells=8)
        try:
            verify_quads(gray, refined, [0], family)
        except FidtrackError:
            pass
    if not wls:
        return
    fg = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [2.0, 0.5]])
    fl = fg + [0.1, -0.05]
    lines = np.array([False, True, False, True])
    w = np.ones(4)
    cov = np.tile(np.eye(2) * 1e-4, (4, 1, 1))
    for cg, cl in ((None, cov), (cov, cov), (None, None)):
        try:
            wls_pose(Features(fg, fl, lines, w, cg, cl), phi_pred=0.0)
        except FidtrackError:
            pass


def _run_slam_kernels() -> None:
    """The scan matcher's kernels run once on a small L-shaped scan (compiled, or loaded from the cache)."""
    from fidtrack.vision.slam.scanmatch import build_grid, correlative_search

    pts = np.column_stack([np.linspace(0, 2, 30), np.r_[np.zeros(15), np.linspace(0, 1, 15)]])
    correlative_search(build_grid(pts), pts, np.zeros(3), 0.2, 0.05, 0.01, exclude=(0.1, 0.02))


def warm_up(family: str = "tag36h11", quiet: bool = False, file=None, background: bool = False,
            wls: bool = True, slam: bool = False) -> float:
    """Compile (or load from the cache) every kernel before a timed loop; return the seconds it took.

    Parameters
    ----------
    family : the marker family the run verifies codes of (the verification kernel's inputs).
    quiet : no line on stderr.
    file : where the line goes (default ``sys.stderr``).
    background : when a compile is due, start it in another process (:func:`build_in_background`) and run
        this one on the interpreted kernels (:func:`refresh` swaps the compiled ones in), instead of waiting.
    wls : load the WLS kernels too (False: a command that solves no WLS, e.g. ``fidtrack detect`` without
        ``--solver wls|ci``, skips their ~0.4 s load; a later call with ``wls=True`` loads them).
    slam : the scan matcher's kernels too (``fidtrack slam``; the background build compiles them as well).

    The line, printed only when a compile is due: ``compiling the compiled kernels (once, ~50 s; later runs
    load them from numba's cache)``. A second call in the same process does nothing.
    """
    global _READY, _INTERPRETED, _WLS_READY
    if slam:  # the scan matcher's kernels: their own check and compile, whatever else is loaded
        t0 = time.perf_counter()
        if not quiet and not compiled_kernels_cached(SLAM_KERNELS):
            print("compiling the scan matcher's kernels (once; later runs load them from numba's cache)",
                  file=file or sys.stderr, flush=True)
        _run_slam_kernels()
        return time.perf_counter() - t0 + warm_up(family, quiet, file, background, wls)
    if _READY and (_WLS_READY or not wls or _INTERPRETED):
        return 0.0
    if _READY:  # the detection kernels are loaded: the WLS ones now
        t0 = time.perf_counter()
        _run_kernels(family, wls=True)
        _WLS_READY = True
        return time.perf_counter() - t0
    t0 = time.perf_counter()
    cached = compiled_kernels_cached(_kernels(wls))
    if background and not cached:
        build_in_background(file)
        _reload_kernels(True)
        _INTERPRETED = _READY = True
        return time.perf_counter() - t0
    if not quiet and not cached:
        print(f"compiling the compiled kernels (once, ~{COMPILE_S} s; later runs load them from numba's cache)",
              file=file or sys.stderr, flush=True)
    _run_kernels(family, wls=wls)
    _READY, _WLS_READY = True, wls
    return time.perf_counter() - t0


def _main(argv=None) -> int:
    """``python -m fidtrack.vision.app.warmup [--lock FILE]``: compile every kernel into numba's cache; the lock
    file (a background build's) is removed at the end."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m fidtrack.vision.app.warmup")
    p.add_argument("--lock", default=None)
    a = p.parse_args(argv)
    try:
        print(f"compiled kernels ready in {warm_up(quiet=True, slam=True):.1f} s", flush=True)
    finally:
        if a.lock:
            Path(a.lock).unlink(missing_ok=True)
    return 0


if __name__ == "__main__":
    sys.exit(_main())
