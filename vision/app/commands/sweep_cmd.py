"""``fidtrack sweep``: a design study over the axes of a config (structures, families, code sizes, cameras,
resolutions, noise, blur, scene sets, solvers), every cell rendered, detected, solved and scored; resumable.
A config with a ``formation`` key is a formation sweep (:mod:`fidtrack.vision.app.formation_sweep`): a
formation file across seeds, sizes, speeds and camera profiles."""

from __future__ import annotations

from fidtrack.vision.app.commands.common import add_force_argument

import sys

from fidtrack.vision.app.cluster import add_cluster_arguments


def add_arguments(p):
    p.add_argument("config", metavar="CONFIG.yaml", help="the sweep's axes and settings (docs/sweeps.md)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder; a rerun into it computes only the frames not there yet")
    from fidtrack.vision.app.commands.common import add_effects_argument

    add_effects_argument(p)
    add_cluster_arguments(p)
    add_force_argument(p, "an existing --out folder of other files")


def run(args) -> int:
    from fidtrack.vision.app.commands.common import check_output_dir

    check_output_dir(args.out, "--out", "sweep", force=args.force)
    from fidtrack.vision.app.formation_sweep import is_formation_sweep

    if is_formation_sweep(args.config):
        return _formation_sweep(args)
    from fidtrack.vision.app.sweep import load_sweep, run_sweep

    cfg = load_sweep(args.config)
    from fidtrack.vision.app.commands.common import load_effects_arg

    profile = load_effects_arg(args.effects)
    if profile is not None:
        from dataclasses import replace

        cfg = replace(cfg, profile=profile)
        print(f"sweep: every cell rendered through the camera profile {profile.name} (the noise and blur axes "
              "are not used)")
    s = run_sweep(cfg, args.out, workers=args.workers, scheduler=args.scheduler, progress=sys.stderr.isatty())
    print(f"sweep {cfg.name}: {s['cells']} cells ({s['complete_before']} complete before this run), "
          f"{s['frames_computed']} frames computed in {s['chunks_computed']} chunks")
    print(f"sweep: wrote {s['table']}, {s['csv']}, {s['bins']}" + "".join(f", {p}" for p in s["plots"]))
    return 0


def _formation_sweep(args) -> int:
    """A formation sweep (a config with a ``formation`` key: :mod:`fidtrack.vision.app.formation_sweep`)."""
    from fidtrack.vision.app.cluster import uses_cluster
    from fidtrack.vision.app.formation_sweep import load_formation_sweep, run_formation_sweep

    uses_cluster(args.workers, args.scheduler)
    cfg = load_formation_sweep(args.config)
    s = run_formation_sweep(cfg, args.out, workers=args.workers, scheduler=args.scheduler)
    print(f"sweep {cfg['name']}: {s['cells']} formation cells, {s['tasks']} runs (cell x mode)")
    print(f"sweep: wrote {s['summary']}, {s['table']}, {s['csv']}")
    return 0


def interrupted(args) -> str:
    """What a Ctrl-C leaves: the frames done in ``--out`` (a rerun computes only the others)."""
    import json
    from pathlib import Path

    n = 0
    store = Path(args.out) / "frames.jsonl"
    for raw in (store.read_bytes().splitlines() if store.is_file() else []):
        try:
            n += len(json.loads(raw)["frames"])
        except (ValueError, KeyError, TypeError):
            continue
    return f"{n} frame(s) done in {args.out}; rerun the same command to resume"
