"""Cost per step of a formation against its size: rendering, detection (with grouping), pose and filtering
apart, for N = 2, 4 and 8 robots in a column (every follower renders its own camera with every other robot
in the scene and runs its own pipeline and DUKF), and how the step time grows with N.

    python bench/bench_formation.py [--steps 60] [--sizes 2 4 8] [--supersample 1]

Every size runs the same number of steps in this process, after one warm-up step (the kernels' compile and
the GL context's first frame are in no timing); the times are CPU-bound wall clock, so state the machine's
load (``uptime``) beside them. The last line fits step time = a + b (N - 1): b is the cost of one more
follower (one more camera frame per step), a what a step costs without one.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from fidtrack.vision.app.formation_run import RenderedFormationSensor, formation_context
from fidtrack.vision.formation.model import Formation, Motion, RobotSpec
from fidtrack.vision.formation.simulate import simulate_formation


def column(n: int, steps: int, supersample: int) -> Formation:
    lead = Motion("figure-eight", speed=0.3, radius=1.5)
    robots = [RobotSpec(0, motion=lead, start=(0.0, 0.0, 0.0))]
    robots += [RobotSpec(i, follows=(i - 1,), separation=0.5) for i in range(1, n)]
    return Formation(robots=tuple(robots), name=f"column{n}", duration=steps / 30.0, rate=30.0, skip_s=0.0,
                     modes=("vision",), supersample=supersample)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--sizes", type=int, nargs="+", default=[2, 4, 8])
    ap.add_argument("--supersample", type=int, default=1)
    a = ap.parse_args()
    from record import Results  # bench/ is on sys.path when this script runs

    from fidtrack.render.renderer import SceneRenderer

    res = Results(__file__)
    from fidtrack.vision.app.warmup import warm_up

    warm_up("tag36h11", quiet=True)
    print(f"load (uptime): {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}; "
          f"{a.steps} steps per size, supersample {a.supersample}")
    print(f"{'N':>3} {'frames/step':>11} {'render ms':>10} {'detect ms':>10} {'pose ms':>8} {'filter ms':>10} "
          f"{'step ms':>8} {'ms/frame':>9}")
    rows, table = [], []
    renderer = None
    for n in a.sizes:
        form = column(n, a.steps, a.supersample)
        ctx = formation_context(form)
        if renderer is None:
            renderer = SceneRenderer(ctx["camera"], supersample=a.supersample)
        warm = RenderedFormationSensor(renderer, ctx, form.with_(duration=1 / 30), "vision")
        simulate_formation(form.with_(duration=1 / 30), "vision", warm, radius=ctx["radius"],
                           half_fov=ctx["half_fov"], T_B_C=ctx["camera"].T_B_C)
        sensor = RenderedFormationSensor(renderer, ctx, form, "vision")
        t0 = time.perf_counter()
        run = simulate_formation(form, "vision", sensor, radius=ctx["radius"], half_fov=ctx["half_fov"],
                                 T_B_C=ctx["camera"].T_B_C)
        wall = time.perf_counter() - t0
        k = len(run.rows)
        sec = {key: 1000 * v / k for key, v in sensor.seconds.items()}
        step = 1000 * wall / k
        rows.append((n, step))
        print(f"{n:>3} {n - 1:>11} {sec['render']:>10.1f} {sec['detect']:>10.1f} {sec['pose']:>8.2f} "
              f"{sec['filter']:>10.2f} {step:>8.1f} {step / (n - 1):>9.1f}")
        table.append([n, n - 1, f"{sec['render']:.1f}", f"{sec['detect']:.1f}", f"{sec['pose']:.2f}",
                      f"{sec['filter']:.2f}", f"{step:.1f}", f"{step / (n - 1):.1f}"])
        for key, v, fmt in (("render", sec["render"], "{:.1f}"), ("detect", sec["detect"], "{:.1f}"),
                            ("pose", sec["pose"], "{:.2f}"), ("filter", sec["filter"], "{:.2f}"),
                            ("step", step, "{:.1f}"), ("per_frame", step / (n - 1), "{:.1f}")):
            res.figure(f"n{n}_{key}_ms", v, f"N = {n}: {key.replace('_', ' ')} per step" if key != "per_frame"
                       else f"N = {n}: step time per follower frame", unit="ms", fmt=fmt, kind="timing")
    res.figure("steps", a.steps, "steps per size", fmt="{:d}")
    res.table("cost", ["N", "frames / step", "render ms", "detect ms", "pose ms", "filter ms", "step ms",
                       "ms / frame"], table)
    if len(rows) >= 2:
        N = np.array([r[0] for r in rows], float)
        T = np.array([r[1] for r in rows])
        b, a0 = np.polyfit(N - 1, T, 1)
        print(f"step time = {a0:.1f} ms + {b:.1f} ms per follower (least squares over N = "
              f"{', '.join(str(r[0]) for r in rows)}): linear in the followers, one camera frame each; "
              f"{T[-1] / T[0]:.2f}x from N = {rows[0][0]} to N = {rows[-1][0]}")
        res.figure("fit_a_ms", a0, "step time without a follower (the fit's a)", unit="ms", fmt="{:.1f}",
                   kind="timing")
        res.figure("fit_b_ms", b, "step time per follower (the fit's b)", unit="ms", fmt="{:.1f}", kind="timing")
        res.figure("growth", T[-1] / T[0], f"step time at N = {rows[-1][0]} over N = {rows[0][0]}", unit="x",
                   fmt="{:.2f}", kind="ratio", noise=0.25)
    renderer.close()
    res.write()


if __name__ == "__main__":
    main()
