"""Chunks of frames or trials, run in this process or on a Dask cluster (``--workers N``, ``--scheduler``).

One engine under ``eval``, ``render``, ``pra-curves`` and ``sweep``:

* **one process** (the default, ``--workers 1``): each chunk runs here, in order; Dask is not imported;
* ``--workers N`` (N > 1): a :class:`distributed.LocalCluster` of N worker processes, one thread each;
* ``--scheduler tcp://HOST:PORT``: an existing cluster (``dask scheduler`` plus ``dask worker`` processes,
  each with fidtrack installed at the same version).

What travels: the settings common to every task (camera, structure, effects, solvers: a few kB) are sent to
every worker once (:meth:`Engine.map`, ``shared``); each task then carries its chunk (a list of frame or
trial indices) and returns its results (rows, and for rendered frames their PNG bytes). What stays on the
worker for its life: its renderer (one OpenGL context) and its pipeline (compiled solvers), held by
:func:`worker_cached`. A chunk's result depends only on the settings, the seed and its indices (frame i is
drawn from ``default_rng([seed, i, ...])``), so a cluster run equals a serial one, whatever the chunking.
"""

from __future__ import annotations

import math
import threading
from concurrent.futures import ThreadPoolExecutor

from fidtrack.vision.errors import PackageError, UsageError

INSTALL = "pip install -e '.[cluster]' (or: pip install 'dask[distributed]')"

_CACHE: dict = {}
_CACHE_LOCK = threading.Lock()
_THREAD: list = []


def add_cluster_arguments(p) -> None:
    """``--workers N`` and ``--scheduler ADDRESS`` on a command's parser."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=1, metavar="N",
                   help="worker processes of a local Dask cluster (default 1: this process, no Dask)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on an existing Dask cluster, e.g. tcp://10.0.0.5:8786")


def uses_cluster(workers: int | None, scheduler: str | None) -> bool:
    """True when the work goes to Dask (``workers > 1`` or a scheduler address)."""
    if workers is not None and workers < 1:
        raise UsageError(f"--workers must be >= 1, got {workers}")
    return scheduler is not None or (workers or 1) > 1


def chunked(items, size: int) -> list[list]:
    """``items`` in consecutive chunks of ``size`` (the last one shorter)."""
    items = list(items)
    return [items[k:k + size] for k in range(0, len(items), max(1, int(size)))]


def chunk_size(n: int, workers: int, per_worker: int = 4, cap: int = 16) -> int:
    """Chunk length for ``n`` items over ``workers``: about ``per_worker`` chunks per worker (so a slow chunk
    does not hold the others up), at most ``cap`` items (a killed run loses at most one chunk per worker)."""
    return max(1, min(cap, math.ceil(n / max(1, workers * per_worker))))


def worker_cached(key, factory):
    """The process's one object for ``key`` (built by ``factory()`` on first use, kept for the process's
    life): the renderer and the pipeline of a worker, reused by every chunk it runs."""
    with _CACHE_LOCK:
        if key not in _CACHE:
            _CACHE[key] = factory()
        return _CACHE[key]


def _single_threaded() -> None:
    """A worker process runs one task at a time and there is one worker process per core: OpenCV and Mesa's
    software rasteriser (llvmpipe) in it use one thread, rather than each spreading over every core."""
    import os

    os.environ.setdefault("LP_NUM_THREADS", "1")  # read when the worker's GL context is created
    import cv2

    cv2.setNumThreads(1)


def _own_thread(fn, *args):
    """Run ``fn(*args)`` on the process's one long-lived work thread: an OpenGL context is current on one
    thread, and Dask may run successive tasks on different threads of its pool."""
    with _CACHE_LOCK:
        if not _THREAD:
            _single_threaded()
            _THREAD.append(ThreadPoolExecutor(max_workers=1, thread_name_prefix="fidtrack-worker"))
    return _THREAD[0].submit(fn, *args).result()


class Engine:
    """Where chunks run: this process, a local cluster or a remote scheduler (use as a context manager).

    Parameters
    ----------
    workers : int
        1: this process, in order, no Dask import; N > 1: a LocalCluster of N processes, one thread each.
    scheduler : str or None
        Address of a running Dask scheduler (``tcp://HOST:PORT``); overrides ``workers``.
    """

    def __init__(self, workers: int = 1, scheduler: str | None = None):
        self.cluster = uses_cluster(workers, scheduler)
        self.workers, self.scheduler = int(workers or 1), scheduler
        self.client = self._local = None

    def __enter__(self):
        if not self.cluster:
            return self
        try:
            import logging

            from distributed import Client, LocalCluster
        except ImportError:
            raise PackageError(f"--workers/--scheduler need Dask's distributed scheduler: {INSTALL}") from None
        if self.scheduler is None:
            self._local = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.ERROR)
            self.client = Client(self._local)
        else:
            try:
                self.client = Client(self.scheduler, timeout="20s")
            except (OSError, TimeoutError, ValueError) as e:
                raise UsageError(f"cannot reach the Dask scheduler at {self.scheduler} ({e})") from None
        return self

    def __exit__(self, *exc) -> None:
        try:
            if self.client is not None:
                self.client.close()
            if self._local is not None:
                self._local.close()
        except (TimeoutError, OSError) as e:  # every result is in hand: a slow shutdown does not fail the run
            import sys

            print(f"fidtrack: the local Dask cluster was slow to shut down ({type(e).__name__}); its worker "
                  "processes were killed", file=sys.stderr)
        self.client = self._local = None

    @property
    def n_workers(self) -> int:
        """Worker processes the chunks are spread over (1 in this process)."""
        if self.client is None:
            return 1
        return max(1, len(self.client.scheduler_info(n_workers=-1).get("workers", {})))

    def map(self, fn, chunks, *shared):
        """``(chunk, fn(*shared, chunk))`` for every chunk, as each finishes (in order in one process).

        ``shared`` is sent to each worker once; ``fn`` must be a module-level function (Dask pickles it by
        name: the workers import fidtrack).
        """
        if self.client is None:
            for c in chunks:
                yield c, fn(*shared, c)
            return
        from distributed import as_completed

        sent = [self.client.scatter([s], broadcast=True)[0] for s in shared]  # a list: one future for s
        futs = {self.client.submit(_own_thread, fn, *sent, c, pure=False): k for k, c in enumerate(chunks)}
        try:
            for fut, res in as_completed(list(futs), with_results=True):
                yield chunks[futs[fut]], res
        finally:
            for fut in futs:
                fut.cancel()
