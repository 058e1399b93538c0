"""``fidtrack pra-curves``' run: :func:`fidtrack.vision.pose.convergence.convergence_curves` with a progress bar,
written to a folder by :mod:`fidtrack.vision.app.reports.convergence`."""

from __future__ import annotations

from pathlib import Path

from fidtrack.vision.app.reports.convergence import write_curves
from fidtrack.vision.pose.convergence import assemble, cases, convergence_curves, run_trials


def run_curves(out_dir: str | Path, trials: int = 30, seed: int = 0, pra_iter: int = 5000, tol: float = 1e-12,
               camera=None, spec=None, progress: bool = False, workers: int = 1, scheduler: str | None = None) -> dict:
    """Run the Monte Carlo and write ``curves.csv``, ``trials.csv``, ``summary.json`` and PNG plots.

    ``workers`` > 1 or ``scheduler``: chunks of trials on Dask workers (:mod:`fidtrack.vision.app.cluster`); trial k of
    case c depends on (seed, c, k) alone, so the files equal a serial run's.
    """
    from fidtrack.vision.app.cluster import uses_cluster

    n = len(cases()) * trials
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, unit="trial", desc="pra-curves")
    try:
        if not uses_cluster(workers, scheduler):
            c = convergence_curves(trials, seed, pra_iter, tol, camera, spec, on_trial=bar.update if bar else None)
        else:
            from fidtrack.vision.app.cluster import Engine, chunk_size, chunked

            which = [(case, k) for case in range(len(cases())) for k in range(trials)]
            ctx = {"seed": seed, "pra_iter": pra_iter, "tol": tol, "camera": camera, "spec": spec}
            results = []
            with Engine(workers, scheduler) as eng:
                for _, res in eng.map(curves_chunk, chunked(which, chunk_size(n, eng.n_workers)), ctx):
                    results += res
                    if bar:
                        bar.update(len(res))
            c = assemble(results, trials, seed, pra_iter, tol)
    finally:
        if bar:
            bar.close()
    return write_curves(out_dir, c)


def curves_chunk(ctx: dict, which) -> list:
    """A worker's task: the trials ``which`` (``(case, k)`` pairs) of :func:`fidtrack.vision.pose.convergence.run_trials`."""
    return run_trials(which, ctx["seed"], ctx["pra_iter"], ctx["tol"], ctx["camera"], ctx["spec"])
