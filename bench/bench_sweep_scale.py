"""How a sweep's time grows with cells, frames and workers, and what the engine costs (docs/sweeps.md).

* sweeps of C cells (envelope, families) x F frames on W workers (1: this process; 2: a LocalCluster), fresh
  folders, wall time of ``run_sweep`` (cluster start-up included) and per frame;
* the scheduler's round trip per task: W workers running empty tasks;
* what a task carries: the pickled cell settings, and what comes back per frame (scores; eval also PNGs).

    python bench/bench_sweep_scale.py [--frames 8] [--quick]
"""

from __future__ import annotations

import argparse
import os
import pickle
import tempfile
import time
from pathlib import Path

import numpy as np
from record import Results

FAMILIES = ["tag36h11", "tag25h9", "DICT_4X4_50", "DICT_5X5_100"]


def _noop(chunk):
    return chunk


def sweep_time(cells: int, frames: int, workers: int, tmp: Path) -> float:
    from fidtrack.vision.app.sweep import AXES, DEFAULTS, SweepConfig, run_sweep

    axes = {a: [DEFAULTS[a]] for a in AXES}
    axes["family"] = FAMILIES[:cells]
    axes["code_size"] = ["quiet-zone"]
    cfg = SweepConfig(axes=axes, name="scale", frames=frames, solvers=("lowe",), chunk=4)
    t0 = time.perf_counter()
    run_sweep(cfg, tmp / f"c{cells}f{frames}w{workers}", workers=workers)
    return time.perf_counter() - t0


def task_overhead(workers: int, n: int = 300) -> float:
    """Seconds per empty task on ``workers`` processes (the cluster already up)."""
    from fidtrack.vision.app.cluster import Engine

    with Engine(workers) as eng:
        list(eng.map(_noop, list(range(20))))  # warm
        t0 = time.perf_counter()
        list(eng.map(_noop, list(range(n))))
        return (time.perf_counter() - t0) / n


def sizes() -> tuple[int, int, int]:
    """Bytes: a cell's pickled settings, one frame's scores (pickled), one eval frame's PNG."""
    from fidtrack.vision.app.render_run import encode_png, render_frames
    from fidtrack.vision.app.sweep import AXES, DEFAULTS, SweepConfig, cells, sweep_chunk

    cfg = SweepConfig(axes={a: [DEFAULTS[a]] for a in AXES}, frames=1)
    cell = cells(cfg)[0]
    res = sweep_chunk((cell, [0]))
    png = encode_png(render_frames(cell, [0])[0][2])
    return len(pickle.dumps(cell)), len(pickle.dumps(res["frames"][0])), len(png)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--quick", action="store_true", help="fewer runs")
    a = ap.parse_args()
    res = Results(__file__)
    F = a.frames
    runs = [(2, F, 1), (4, F, 1), (2, 2 * F, 1), (4, F, 2), (2, 2 * F, 2)] if not a.quick else [(2, F, 1), (2, F, 2)]
    print(f"{os.cpu_count()} cores, load average (1 min) {os.getloadavg()[0]:.1f} at the start")
    cs, fs, png = sizes()
    res.figure("cell_bytes", cs, "sent per task: the cell's settings", unit="B", fmt="{:d}", kind="exact")
    res.figure("frame_bytes", fs, "back per frame: scores", unit="B", fmt="{:d}", kind="exact")
    res.figure("png_kB", png / 1e3, "back per frame: the PNG (eval, render)", unit="kB", fmt="{:.0f}", kind="timing")
    t_local, t_sched = task_overhead(1), task_overhead(2)
    print(f"sent per task: the cell's settings {cs} B (+ the frame indices); back per frame: scores {fs} B "
          f"(sweep), + PNG {png / 1e3:.0f} kB (eval, render)")
    print(f"round trip per empty task: in this process {1e6 * t_local:.1f} us; through the scheduler to 2 "
          f"local workers {1e3 * t_sched:.2f} ms")
    res.figure("task_local_us", 1e6 * t_local, "round trip per empty task, in this process", unit="us", fmt="{:.1f}",
               kind="timing")
    res.figure("task_sched_ms", 1e3 * t_sched, "round trip per empty task, through the scheduler to 2 local workers",
               unit="ms", fmt="{:.2f}", kind="timing")
    rows = []
    print("\n| cells | frames a cell | workers | wall (s) | per frame (ms) |\n|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for c, f, w in runs:
            t = sweep_time(c, f, w, Path(tmp))
            print(f"| {c} | {f} | {w} | {t:.1f} | {1e3 * t / (c * f):.0f} |", flush=True)
            rows.append([c, f, w, f"{t:.1f}", f"{1e3 * t / (c * f):.0f}"])
    res.table("runs", ["cells", "frames a cell", "workers", "wall (s)", "per frame (ms)"], rows)
    res.write()
    print(f"\nload average (1 min) {os.getloadavg()[0]:.1f} at the end; numpy {np.__version__}")


if __name__ == "__main__":
    main()
