"""``fidtrack track``: leader-follower tracking runs, every filter on the same measurements."""

from __future__ import annotations

from fidtrack.vision.app.commands.common import add_effects_argument, add_force_argument

import sys
from pathlib import Path


def add_arguments(p):
    p.add_argument("--scenario", default="standard", help="standard | steps | straight | turn | s-curve | "
                   "stop-and-go | FILE.yaml")
    p.add_argument("--measurements", default="synthetic", help="synthetic | render")
    p.add_argument("--filter", default="all", help="dukf | ukf | ekf | all")
    p.add_argument("--closed-loop", action="store_true", help="the follower's controller uses the DUKF's estimates")
    p.add_argument("--dropout", type=float, default=None, help="fraction of frames dropped (overrides the scenario)")
    p.add_argument("--outliers", type=float, default=None, help="fraction of gross outliers (overrides)")
    p.add_argument("--seed", type=int, default=None, help="random seed (overrides the scenario's)")
    p.add_argument("--save-frames", default=None, metavar="DIR",
                   help="with --measurements render: keep every rendered frame as DIR/<t seconds>.png")
    p.add_argument("--no-roi", action="store_true",
                   help="with --measurements render: search every frame whole (default: the leader in a region of "
                        "interest around its predicted faces)")
    add_effects_argument(p)
    p.add_argument("--tum", default=None, metavar="DIR",
                   help="the leader's relative pose track in TUM format: truth, measured and each filter, for evo")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder: steps.csv, summary.json, estimates.png, errors.png")
    add_force_argument(p, "an existing --out folder of other files")


def run(args) -> int:
    from fidtrack.vision.app.commands.common import check_output_dir

    check_output_dir(args.out, "--out", "track", force=args.force)
    check_output_dir(args.tum, "--tum", "track", kind="tum", force=args.force)
    check_output_dir(args.save_frames, "--save-frames", "track", kind="frames", force=args.force)
    from fidtrack.vision.errors import UsageError
    from fidtrack.vision.app.track_run import run_track
    from fidtrack.vision.track.filters import FILTERS
    from fidtrack.vision.track.scenarios import load_scenario

    sc = load_scenario(args.scenario)
    for k in ("dropout", "outliers", "seed"):
        if getattr(args, k) is not None:
            sc = sc.with_(**{k: getattr(args, k)})
    if not (0 <= sc.dropout < 1 and 0 <= sc.outliers < 1):
        raise UsageError("--dropout and --outliers must be in [0, 1)")
    filters = tuple(FILTERS) if args.filter == "all" else (args.filter,)
    if any(f not in FILTERS for f in filters):
        raise UsageError(f"unknown --filter {args.filter!r}; use dukf, ukf, ekf or all")
    if args.measurements not in ("synthetic", "render"):
        raise UsageError("--measurements must be synthetic or render")
    if args.save_frames and args.measurements != "render":
        raise UsageError("--save-frames needs --measurements render")
    from fidtrack.vision.app.commands.common import load_effects_arg

    profile = load_effects_arg(args.effects)
    if profile is not None and args.measurements != "render":
        raise UsageError("--effects needs --measurements render")
    source, renderer = None, None
    if args.measurements == "render":
        from fidtrack.markers.structure import load_structure
        from fidtrack.render.renderer import SceneRenderer
        from fidtrack.vision.app.rendered_measurements import RenderedMeasurements
        from fidtrack.vision.camera.model import CameraModel

        from fidtrack.render.camera import sensor_camera

        cam = CameraModel.default()
        renderer = SceneRenderer(cam if profile is None else sensor_camera(cam, profile))
        source = RenderedMeasurements(renderer, cam, load_structure(), save_dir=args.save_frames, roi=not args.no_roi,
                                      profile=profile, seed=sc.seed)
    try:
        s = run_track(sc, args.out, filters, source=source, closed_loop=args.closed_loop,
                      progress=sys.stderr.isatty(), tum=args.tum)
    finally:
        if renderer is not None:
            renderer.close()
    for name, v in s["filters"].items():
        r = v["rmse"]
        print(f"{name}: RMSE e {r['e']:.4f} m, alpha {r['alpha']:.4f}, theta {r['theta']:.4f} rad, "
              f"v1 {r['v1']:.4f} m/s, w1 {r['w1']:.4f} rad/s; gated {v['gated']}; {v['ms_per_step']:.2f} ms/step")
    if "formation" in s:
        print(f"formation: separation RMSE {s['formation']['separation_rmse_m']:.4f} m, bearing RMSE "
              f"{s['formation']['bearing_rmse_deg']:.3f} deg")
    if source is not None:
        print(f"rendered measurements: {source.report()}")
    print(f"track: wrote {Path(args.out) / 'steps.csv'}, summary.json, estimates.png, errors.png"
          + (f"; TUM tracks in {args.tum}" if args.tum else ""))
    return 0
