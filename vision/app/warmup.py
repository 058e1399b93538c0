"""The compiled kernels (numba) made ready before a timed loop, and said so when they have to be compiled.

fidtrack's inner loops are numba kernels (:mod:`fidtrack.vision.detect.refine_kernel`,
:mod:`fidtrack.vision.detect.verify_kernel`, :mod:`fidtrack.vision.estimation2d.wls_kernel`), compiled on their
first call and cached on disk (``cache=True``): the first run after an install (or a change of their source)
compiles them, which takes tens of seconds; every later run loads them from the cache in well under a second.
:func:`warm_up` runs each kernel once on tiny inputs of the types the pipeline gives them (grey ``uint8``
frames, ``float32`` crops, float64 features), so the compile or the cache load happens before a command's
progress bar starts and outside every recorded time, and prints one line on stderr first when a compile is
due.
"""

from __future__ import annotations

import sys
import time

import numpy as np

#: the kernels called from Python (module, function): the ones whose cache says whether a compile is due
KERNELS = (("fidtrack.vision.detect.refine_kernel", "refine_kernel"),
           ("fidtrack.vision.detect.verify_kernel", "verify_kernel"),
           ("fidtrack.vision.estimation2d.wls_kernel", "solve"),
           ("fidtrack.vision.estimation2d.wls_kernel", "stationary"),
           ("fidtrack.vision.slam.scanmatch", "_coarse_scores"),
           ("fidtrack.vision.slam.scanmatch", "_branch_and_bound"))

#: about how long the compile takes, in seconds (51 s on a 2-core machine: ``NUMBA_CACHE_DIR=$(mktemp -d) python -c
#: "from fidtrack.vision.app.warmup import warm_up; print(warm_up())"`` prints it)
COMPILE_S = 50

_READY = False


def compiled_kernels_cached() -> bool:
    """Whether numba's on-disk cache holds every kernel of :data:`KERNELS` for its current source (False when
    numba's cache cannot be read: the warm-up then announces a compile that may turn out to be a load)."""
    import importlib

    try:
        for mod, name in KERNELS:
            disp = getattr(importlib.import_module(mod), name)
            if not disp._cache._cache_file._load_index():  # {} when absent or stale (its source changed)
                return False
        return True
    except Exception:  # noqa: BLE001 - numba's private cache layout; on any doubt, say a compile may come
        return False


def _square_image() -> tuple[np.ndarray, np.ndarray]:
    """A 64 x 64 grey frame with one dark 32 px square on white, and the square's corners (1, 4, 2)."""
    img = np.full((64, 64), 230, np.uint8)
    img[16:48, 16:48] = 20
    return img, np.array([[[15.5, 15.5], [47.5, 15.5], [47.5, 47.5], [15.5, 47.5]]])


def _run_kernels(family: str) -> None:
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
    from fidtrack.vision.slam.scanmatch import build_grid, correlative_search

    pts = np.column_stack([np.linspace(0, 2, 30), np.r_[np.zeros(15), np.linspace(0, 1, 15)]])
    correlative_search(build_grid(pts), pts, np.zeros(3), 0.2, 0.05, 0.01, exclude=(0.1, 0.02))


def warm_up(family: str = "tag36h11", quiet: bool = False, file=None) -> float:
    """Compile (or load from the cache) every kernel before a timed loop; return the seconds it took.

    Parameters
    ----------
    family : the marker family the run verifies codes of (the verification kernel's inputs).
    quiet : no line on stderr.
    file : where the line goes (default ``sys.stderr``).

    The line, printed only when a compile is due: ``compiling the compiled kernels (once, ~50 s; later runs
    load them from numba's cache)``. A second call in the same process does nothing.
    """
    global _READY
    if _READY:
        return 0.0
    t0 = time.perf_counter()
    if not quiet and not compiled_kernels_cached():
        print(f"compiling the compiled kernels (once, ~{COMPILE_S} s; later runs load them from numba's cache)",
              file=file or sys.stderr, flush=True)
    _run_kernels(family)
    _READY = True
    return time.perf_counter() - t0
