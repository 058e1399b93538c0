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
    from fidtrack.vision.app.view.server import add_serve_arguments

    add_serve_arguments(p, "the top view of every robot, per follower its estimates and counters; this process "
                           "only, not with --workers/--scheduler")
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
    from fidtrack.vision.app.view.server import check_pace, parse_address
    from fidtrack.vision.errors import UsageError

    serve = parse_address(args.serve) if args.serve is not None else None
    check_pace(args.pace, serve, "formation")
    check_output_dir(args.out, "--out", "formation", force=args.force)
    from fidtrack.vision.app.formation_run import run_formation
    from fidtrack.vision.app.cluster import uses_cluster

    if uses_cluster(args.workers, args.scheduler) and serve is not None:
        raise UsageError("--serve shows the run as it goes in this process: drop --workers/--scheduler")
    form = load(args)
    view = open_view(form, serve, args.pace) if serve is not None else None
    res = None
    try:
        res = run_formation(form, args.out, workers=args.workers, scheduler=args.scheduler, progress=not args.quiet,
                            observer=None if view is None else view.publish)
    finally:
        if view is not None:
            view.finish(None if res is None else res["summary"])  # the page gets the summary, then it stops
    s = res["summary"]
    for line in summary_lines(form, s):
        print(line)
    print(f"formation: wrote {res['steps']}, summary.json, " + ", ".join(p.name for p in res["plots"])
          + f", {res['report'].name}")
    return 0


def open_view(form, serve, pace):
    """The live view of ``--serve`` (:class:`fidtrack.vision.app.view.server.FormationView`), bound and
    announced on stderr; its ``/info``: the formation's robots, graph, body radius, rate and modes."""
    import sys

    from fidtrack.vision.app.formation_run import formation_context
    from fidtrack.vision.app.view.server import FormationView, announce

    ctx = formation_context(form)
    info = {"formation": form.name, "robots": list(form.ids), "followers": list(form.followers),
            "graph": {str(r.id): list(r.follows) for r in form.robots}, "radius_m": ctx["radius"],
            "half_fov_rad": ctx["half_fov"], "rate_hz": form.rate, "duration_s": form.duration,
            "steps": form.steps + 1, "modes": list(form.modes), "hold_s": form.hold_s}
    view = FormationView(serve[0], serve[1], info, pace=pace)
    announce(view, "formation", lambda m: print(m, file=sys.stderr, flush=True))
    return view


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
                   + ("" if not ov else "; vision/truth " + " ".join(
                       f"{k} {'n/a (truth error 0)' if v is None else f'{v:.2f}'}" for k, v in ov.items()))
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
