"""The family study, now a sweep config: ``assets/sweeps/family_study.yaml`` (4 families x envelope, far and
clutter frames = 12 cells). This wrapper runs it as ``fidtrack sweep`` does and prints its table::

    python bench/family_study.py [--out study] [--frames 144] [--workers N | --scheduler ADDRESS]

equivalent to ``fidtrack sweep assets/sweeps/family_study.yaml --out study``. Face recall per distance and
heading bin is in ``study/bins.csv`` and ``study/table.md``; wrong ids on the clutter cells in ``table.csv``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

CONFIG = Path(__file__).resolve().parents[1] / "assets" / "sweeps" / "family_study.yaml"


def main() -> None:
    from fidtrack.vision.app.sweep import load_sweep, run_sweep

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="family_study")
    ap.add_argument("--frames", type=int, default=None, help="frames per cell (default: the config's 144)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--scheduler", default=None)
    a = ap.parse_args()
    cfg = load_sweep(CONFIG)
    if a.frames is not None:
        cfg.frames = a.frames
    s = run_sweep(cfg, a.out, workers=a.workers, scheduler=a.scheduler, progress=True)
    print(Path(s["table"]).read_text())


if __name__ == "__main__":
    main()
