"""``fidtrack eval --count N --workers 1`` against ``--workers 2`` (a LocalCluster of 2 processes): wall time of
each (fresh output folders, fresh processes, one run each), their ratio and the target (issue 19: <= 0.65 on a
2-core machine). The two runs' frames.csv are compared too (every column but the timing column ``ms``).

    python bench/bench_workers.py [--count 288] [--workers 2]

The time is the whole command's: start-up (the cluster's too), rendering, detection, every solver, writing.
"""

from __future__ import annotations

import argparse
import csv
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from record import Results

TARGET = 0.65


def run(out: Path, count: int, workers: int) -> tuple[float, float]:
    """Wall time (s) and CPU time (s, user + system of the command and its worker processes)."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "fidtrack.vision.app.cli", "eval", "--out", str(out), "--count", str(count),
                    "--workers", str(workers)], check=True, stdout=subprocess.DEVNULL,
                   env=dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).resolve().parents[1]),
                                                                    os.environ.get("PYTHONPATH", "")])))
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def same_frames(a: Path, b: Path) -> bool:
    ra, rb = (list(csv.DictReader((d / "frames.csv").open())) for d in (a, b))
    def kept(row: dict) -> dict:  # every column but the timings ("ms", and the stages' "detect_ms", ...)
        return {k: v for k, v in row.items() if k != "ms" and not k.endswith("_ms")}

    return len(ra) == len(rb) and all(kept(x) == kept(y) for x, y in zip(ra, rb))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=288, help="envelope frames (the side sweep gets as many)")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    res = Results(__file__)
    res.measures("fidtrack.vision.app.evaluate", "fidtrack.vision.app.cluster", "fidtrack.vision.app.commands.eval_cmd")
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        one, cpu1 = run(Path(tmp) / "w1", a.count, 1)
        many, cpun = run(Path(tmp) / "wn", a.count, a.workers)
        same = same_frames(Path(tmp) / "w1", Path(tmp) / "wn")
    ratio = many / one
    print(f"eval --count {a.count} (+ {a.count} side frames) on {os.cpu_count()} cores; load average (1 min) "
          f"{load0:.1f} before, {os.getloadavg()[0]:.1f} after (other work on the machine slows both runs)")
    print(f"--workers 1: {one:.1f} s   --workers {a.workers}: {many:.1f} s   ratio {ratio:.3f} "
          f"(target <= {TARGET}: {'met' if ratio <= TARGET else 'not met'})")
    print(f"CPU time (all processes): --workers 1 {cpu1:.1f} s ({cpu1 / one:.2f} cores busy), --workers {a.workers} "
          f"{cpun:.1f} s ({cpun / many:.2f} cores busy): a loaded machine gives the runs fewer cores than it has")
    cores = min(a.workers, os.cpu_count() or 1)
    floor = cpu1 / cores  # the one-process run's CPU work spread over every core: no schedule does better
    print(f"floor: the --workers 1 run's {cpu1:.1f} s of CPU on {cores} cores takes at least {floor:.1f} s, a ratio "
          f"of {floor / one:.3f} at best (target {TARGET}: {'reachable' if floor / one <= TARGET else 'not reachable'}"
          f" on this machine)")
    print(f"frames.csv identical but for the timing column: {'yes' if same else 'NO'}")
    res.figure("count", a.count, "envelope frames (and as many side frames)", fmt="{:d}")
    res.figure("workers", a.workers, "worker processes", fmt="{:d}")
    res.figure("one_s", one, "--workers 1, wall", unit="s", fmt="{:.1f}", kind="timing")
    res.figure("many_s", many, f"--workers {a.workers}, wall", unit="s", fmt="{:.1f}", kind="timing")
    res.figure("ratio", ratio, f"--workers {a.workers} / --workers 1", fmt="{:.3f}", target=TARGET, kind="ratio",
               noise=0.3)
    res.figure("cpu1_s", cpu1, "--workers 1, CPU time of all processes", unit="s", fmt="{:.1f}", kind="timing")
    res.figure("cores_busy", cpu1 / one, "--workers 1, cores kept busy", fmt="{:.2f}", kind="timing")
    res.figure("floor_ratio", floor / one, "the best ratio that CPU time allows", fmt="{:.3f}", target=TARGET,
               kind="timing")
    res.figure("same", "yes" if same else "NO", "frames.csv identical but for the timing column")
    res.write()


if __name__ == "__main__":
    main()
