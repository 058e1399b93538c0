"""``fidtrack formation``: a formation of N robots run from vision alone, beside its truth and raw baselines
(:mod:`fidtrack.vision.app.formation_run`; docs/formation.md)."""

from __future__ import annotations


from fidtrack.vision.app.cluster import add_cluster_arguments
from fidtrack.vision.app.commands.common import add_force_argument


def add_arguments(p):
    p.add_argument("formation", metavar="FORMATION.yaml",
                   help="the formation: robots, graph, controls, lead motion, settings (docs/formation.md); "
                        "shipped ones: fidtrack.assets formations/ (wedge5, column8, occlusion)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder: steps.jsonl, summary.json, topview.png, errors.png, occlusions.png, "
                        "report.html")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="seconds (overrides the file's)")
    p.add_argument("--seed", type=int, default=None, help="random seed (overrides the file's)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument("--modes", default=None, metavar="LIST",
                   help="comma-separated modes among vision, truth, raw (overrides the file's)")
    add_cluster_arguments(p)
    add_force_argument(p, "an existing --out folder of other files")


def load(args):
    """The formation of ``args`` with the command line's overrides."""
    from fidtrack.vision.errors import UsageError
    from fidtrack.vision.formation.model import MODES, load_formation

    form = load_formation(args.formation)
    kw = {}
    if args.duration is not None:
        if not args.duration > form.skip_s:
            raise UsageError(f"--duration must be longer than the formation's skip_s ({form.skip_s:g} s)")
        kw["duration"] = args.duration
    if args.seed is not None:
        kw["seed"] = args.seed
    if args.modes is not None:
        modes = tuple(m.strip() for m in args.modes.split(",") if m.strip())
        if not modes or any(m not in MODES for m in modes) or len(set(modes)) != len(modes):
            raise UsageError(f"--modes must be distinct modes among {', '.join(MODES)}, got {args.modes!r}")
        kw["modes"] = modes
    return form.with_(**kw) if kw else form


def run(args) -> int:
    from fidtrack.vision.app.commands.common import check_output_dir

    check_output_dir(args.out, "--out", "formation", force=args.force)
    from fidtrack.vision.app.formation_run import run_formation
    from fidtrack.vision.app.cluster import uses_cluster

    uses_cluster(args.workers, args.scheduler)
    form = load(args)
    res = run_formation(form, args.out, workers=args.workers, scheduler=args.scheduler, progress=not args.quiet)
    s = res["summary"]
    for line in summary_lines(form, s):
        print(line)
    print(f"formation: wrote {res['steps']}, summary.json, " + ", ".join(p.name for p in res["plots"])
          + f", {res['report'].name}")
    return 0


def summary_lines(form, s: dict) -> list[str]:
    """The lines the command prints: per follower each mode's error RMS and the vision / truth ratio, its
    occlusions, longest gap and stops; the closest approach; the string stability."""
    out = []
    main = "vision" if "vision" in s["modes"] else form.modes[0]
    for rid in form.followers:
        key = str(rid)
        parts = []
        for m in form.modes:
            f = s["modes"][m]["followers"][key]
            parts.append(f"{m} {1000 * f['separation_rmse_m']:.1f} mm"
                         + (f" {f['bearing_rmse_deg']:.2f} deg" if "bearing_rmse_deg" in f else ""))
        ov = s["over_truth"].get(key, {}).get("vision")
        f = s["modes"][main]["followers"][key]
        out.append(f"robot {rid} (follows {', '.join(map(str, form.robot(rid).follows))}): " + "; ".join(parts)
                   + ("" if not ov else "; vision/truth " + " ".join(f"{k} {v:.2f}" for k, v in ov.items()))
                   + f"; occlusions {f['occlusions']} ({f['wholly_hidden']} wholly hidden), longest gap "
                     f"{f['longest_gap_s']:.2f} s, stops {len(f['stops'])}")
    ca = s["modes"][main]["closest_approach"]
    out.append(f"closest approach ({main}): {ca['distance_m']:.3f} m, robots {ca['robots']} at t = {ca['t']:.2f} s "
               f"(body diameter {ca['body_diameter_m']:.3f} m: {'clear' if ca['clear'] else 'COLLISION'})")
    links = s["modes"][main]["string_stability"]
    if links:
        out.append("string stability (separation RMS over the leader link's): "
                   + ", ".join(f"{l_['leader']}->{l_['follower']} {l_['separation_ratio']:.2f}" for l_ in links))
    return out
