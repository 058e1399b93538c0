"""Formation sweeps (``fidtrack sweep CONFIG.yaml --out DIR`` with a ``formation`` key): one formation file
run across seeds and parameters, every (cell, mode) a task of the engine, on this process or Dask.

A config (YAML; docs/formation.md, "Sweeps")::

    name: wedge-speeds
    formation: ../formations/wedge5.yaml   # relative to the config
    duration: 10                           # s, overrides the formation's (optional)
    modes: [vision, truth]                 # overrides the formation's (optional)
    seed: [0, 1]                           # axes: one value or a list each
    robots: [3, 5]                         # a shape's robot count (the formation must have a shape)
    speed: [0.5, 1.0]                      # the lead profile's speed scale (speed_scale)
    effects: [camera-like, clean]          # the camera profile of the rendered frames

Unknown keys are refused with the known ones named. Outputs: ``sweep.json`` (the config and its cells),
``summary.json`` (per cell and mode the formation summary of :func:`fidtrack.vision.formation.simulate.summarise`,
and the cells' timings under ``timings``: the only part that differs between a serial and a Dask run), and
``table.md`` / ``table.csv`` (per cell: the worst follower's separation and bearing RMS per mode, the worst
vision / truth ratio, the closest approach, occlusions, the longest gap, the stops).
"""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path

from fidtrack.vision.errors import UsageError

AXES = ("seed", "robots", "speed", "effects")
SETTINGS = ("name", "formation", "duration", "modes")


def is_formation_sweep(path) -> bool:
    """True when the sweep config at ``path`` is a formation sweep (it has a ``formation`` key)."""
    from fidtrack.vision.config import read_mapping

    d = read_mapping(Path(path), "sweep config")
    return "formation" in d


def load_formation_sweep(path) -> dict:
    """The config's settings and its cells, each a :class:`~fidtrack.vision.formation.model.Formation`."""
    import yaml

    from fidtrack.vision.config import check_keys, read_mapping
    from fidtrack.vision.formation.model import formation_from_dict

    p = Path(path)
    d = read_mapping(p, "sweep config")
    where = f"sweep config {p}"
    check_keys(sorted(d), AXES + SETTINGS, where)
    fpath = (p.parent / str(d["formation"])).resolve()
    try:
        base = yaml.safe_load(fpath.read_text())
    except OSError as e:
        raise UsageError(f"{where}: cannot read the formation {fpath}: {e.strerror or e}") from None
    if not isinstance(base, dict):
        raise UsageError(f"{where}: the formation {fpath} is not a mapping")
    axes = {}
    for a in AXES:
        v = d.get(a)
        axes[a] = [None] if v is None else (v if isinstance(v, list) else [v])
        if not axes[a]:
            raise UsageError(f"{where}: axis {a!r} has no value")
    if axes["robots"] != [None] and "shape" not in base:
        raise UsageError(f"{where}: the robots axis needs a formation with a shape, {fpath.name} lists its robots")
    cells = []
    for combo in itertools.product(*(axes[a] for a in AXES)):
        values = dict(zip(AXES, combo))
        fd = json.loads(json.dumps(base))
        if values["seed"] is not None:
            fd["seed"] = values["seed"]
        if values["robots"] is not None:
            fd["shape"] = {**fd["shape"], "robots": values["robots"]}
        if values["speed"] is not None:
            fd["speed_scale"] = values["speed"]
        if values["effects"] is not None:
            fd["effects"] = values["effects"]
        if "duration" in d:
            fd["duration"] = d["duration"]
        if "modes" in d:
            fd["modes"] = d["modes"]
        label = ", ".join(f"{a}={v}" for a, v in values.items() if v is not None) or "base"
        form = formation_from_dict(fd, fpath.parent, f"{where} ({label})", fpath.stem)
        cells.append({"id": f"c{len(cells):03d}", "values": values, "label": label, "formation": form})
    return {"name": str(d.get("name", p.stem)), "formation": str(fpath), "axes": axes, "cells": cells}


def _task(progress, job):
    from fidtrack.vision.app.formation_run import run_mode

    cell_id, form, mode = job
    res = run_mode(form, mode, progress)
    return {"cell": cell_id, "mode": mode, "summary": res["summary"], "counts": res["counts"],
            "timings": res["timings"]}


def run_formation_sweep(cfg: dict, out_dir, workers: int = 1, scheduler: str | None = None,
                        progress: bool = False) -> dict:
    """Run every cell's modes and write ``sweep.json``, ``summary.json`` and the tables."""
    from fidtrack.vision.app.cluster import Engine
    from fidtrack.vision.app.formation_run import compare, formation_context

    for c in cfg["cells"]:
        formation_context(c["formation"])  # a bad structure or camera stops the run before any output
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.json").write_text(json.dumps({"name": cfg["name"], "formation": cfg["formation"],
                                                "axes": cfg["axes"],
                                                "cells": [{"id": c["id"], **c["values"]} for c in cfg["cells"]]},
                                               indent=1))
    jobs = [(c["id"], c["formation"], m) for c in cfg["cells"] for m in c["formation"].modes]
    got = {}
    with Engine(workers, scheduler) as eng:
        for _, res in eng.map(_task, jobs, progress):
            got[(res["cell"], res["mode"])] = res
    cells, timings = [], {}
    for c in cfg["cells"]:
        form = c["formation"]
        modes = {m: got[(c["id"], m)]["summary"] for m in form.modes}
        cells.append({"id": c["id"], "values": c["values"], "modes": modes, "over_truth": compare(form, modes),
                      "counts": {m: got[(c["id"], m)]["counts"] for m in form.modes}})
        timings[c["id"]] = {m: got[(c["id"], m)]["timings"] for m in form.modes}
    summary = {"name": cfg["name"], "cells": cells, "timings": {"cells": timings, "workers": workers
                                                                 if scheduler is None else scheduler}}
    from fidtrack.vision.app.reports.formation import _finite

    (out / "summary.json").write_text(json.dumps(_finite(summary), indent=1))
    rows = table_rows(cells)
    with (out / "table.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    md = ["| " + " | ".join(rows[0]) + " |", "|" + "---|" * len(rows[0])]
    md += ["| " + " | ".join(str(v) for v in r.values()) + " |" for r in rows]
    (out / "table.md").write_text(f"# formation sweep {cfg['name']}\n\n" + "\n".join(md) + "\n")
    return {"cells": len(cells), "tasks": len(jobs), "summary": out / "summary.json", "table": out / "table.md",
            "csv": out / "table.csv"}


def table_rows(cells: list) -> list[dict]:
    """One row per cell: its values, per mode the worst follower's separation (mm) and bearing (deg) RMS, the
    worst vision / truth separation ratio, the closest approach (m), occlusions, the longest gap (s), stops."""
    rows = []
    for c in cells:
        r = {"cell": c["id"], **{a: ("" if v is None else v) for a, v in c["values"].items()}}
        main = "vision" if "vision" in c["modes"] else next(iter(c["modes"]))
        for m, s in c["modes"].items():
            f = s["followers"].values()
            r[f"{m} sep mm"] = round(1000 * max(x["separation_rmse_m"] for x in f), 2)
            r[f"{m} bearing deg"] = round(max(x.get("bearing_rmse_deg", 0.0) for x in f), 3)
        ratios = [v["vision"]["separation"] for v in c["over_truth"].values()
                  if "vision" in v and v["vision"]["separation"] is not None]
        r["vision/truth sep (worst)"] = round(max(ratios), 3) if ratios else ""
        s = c["modes"][main]
        r["closest m"] = round(s["closest_approach"]["distance_m"], 3)
        r["occlusions"] = sum(x["occlusions"] for x in s["followers"].values())
        r["longest gap s"] = round(max(x["longest_gap_s"] for x in s["followers"].values()), 3)
        r["stops"] = sum(len(x["stops"]) for x in s["followers"].values())
        rows.append(r)
    return rows
