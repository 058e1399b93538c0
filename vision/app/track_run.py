"""``fidtrack track``'s run: :func:`fidtrack.vision.track.simulate.simulate` with a progress bar, written to a folder."""

from __future__ import annotations

from fidtrack.vision.app.reports.tracking import write_track, write_track_tum
from fidtrack.vision.track.filters import FilterConfig
from fidtrack.vision.track.scenarios import Scenario
from fidtrack.vision.track.simulate import simulate


def run_track(sc: Scenario, out_dir, filters=("dukf", "ukf", "ekf"), source=None, closed_loop: bool = False,
              cfg: FilterConfig | None = None, skip: float = 2.0, plots: bool = True, progress: bool = False,
              tum=None) -> dict:
    """Simulate ``sc`` with every filter of ``filters`` on the same measurements, write ``steps.csv``,
    ``summary.json`` and the plots to ``out_dir`` (and TUM tracks to ``tum``); return the summary."""
    from fidtrack.vision.app.warmup import warm_up

    warm_up()  # the kernels' compile (once) in no step's time and before the bar
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=int(round(sc.duration * sc.camera_rate)) + 1, unit="frame", desc=f"track {sc.name}")
    try:
        run = simulate(sc, filters, source, closed_loop, cfg, skip, on_frame=bar.update if bar else None)
    finally:
        if bar:
            bar.close()
    if tum is not None:
        write_track_tum(tum, run.rows, run.filters)
    return write_track(out_dir, run, plots)
