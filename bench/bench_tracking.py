"""The tracking table of docs/benchmarks.md: the two rendered leader-follower runs through ``fidtrack track``
and ``bench/tracking_table.py``'s table and targets, recorded (``bench/results/bench_tracking.json``).

    python bench/bench_tracking.py

runs, in a temporary folder, what the page shows::

    fidtrack track --scenario standard --measurements render --out t_standard
    fidtrack track --scenario steps --measurements render --out t_steps
    python bench/tracking_table.py t_standard t_steps --clean t_standard
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from record import Results
from tracking_table import HEADER, tables


def main() -> int:
    from fidtrack.vision.app.cli import main as cli

    res = Results(__file__)
    with tempfile.TemporaryDirectory(prefix="bench_tracking_") as tmp:
        runs = []
        for sc in ("standard", "steps"):
            out = Path(tmp) / f"t_{sc}"
            code = cli(["track", "--scenario", sc, "--measurements", "render", "--out", str(out)])
            if code:
                print(f"fidtrack track --scenario {sc} failed, exit {code}", file=sys.stderr)
                return code
            runs.append(str(out))
        rows, verdicts = tables(runs, runs[0])
    res.table("runs", HEADER, rows, exact=True)
    vt, seen = [], {}
    for name, what, val, ok in verdicts:
        run = name.split(" (")[0]
        key = f"{run}_{''.join(c if c.isalnum() else '_' for c in what.lower())}".strip("_")
        seen[key] = seen.get(key, 0) + 1
        key += f"_{seen[key]}" if seen[key] > 1 or "recovery" in what else ""
        f = res.figure(key, 1 if ok else 0, f"{name}: {what}", fmt="{:d}", target=1, op="==")
        vt.append([name, what, "-" if val is None else f"{val:.4g}", f["verdict"]])
        res.figure(key + "_value", float("nan") if val is None else val, f"{name}: {what}, measured", fmt="{:.4g}")
    res.table("targets", ["run", "target", "measured", "verdict"], vt, exact=True)
    res.write()
    return 0


if __name__ == "__main__":
    sys.exit(main())
