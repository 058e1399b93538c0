"""``fidtrack formation``: a formation run in every mode, the modes on this process or on Dask, then the report.

Each mode (``vision``, ``truth``, ``raw``: :mod:`fidtrack.vision.formation.simulate`) is one task of the
engine (:class:`fidtrack.vision.app.cluster.Engine`): with ``--workers 2`` the rendered modes run side by
side. A task's result depends only on the formation and its mode (frame ``k`` of follower ``f`` in mode ``m``
drawn from ``default_rng([seed, m, k, f])``), so a Dask run writes the same ``summary.json`` as a serial one
but for its ``timings``.

The vision sensor (:class:`RenderedFormationSensor`): per step and follower, the follower's camera frame is
rendered from its own pose with every other robot in the scene (robots hide one another; a follower sees
robots that are not its leader), and the frame goes through its own
:class:`fidtrack.vision.pipeline.Pipeline` (the code path of real frames: detection, grouping by robot id,
pose) with a DUKF per leader (``max_gap_s = hold_s``: a leader unmeasured for longer is dropped as lost).
The raw mode uses the same sensor without a filter. A robot wholly outside the follower camera's view cone
(its bounding sphere beyond one of the cone's planes, :func:`view_planes`) is left out of the scene: the
frame is the same, pixel for pixel, without its draw calls (tests/test_formation_run.py).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from fidtrack.vision.errors import UsageError

MODE_INDEX = {"vision": 0, "truth": 1, "raw": 2}
#: the pipeline's counters a formation summary keeps, per follower (filter resets and losses, failed solves)
KEPT_COUNTS = ("failed_solves", "gated", "relocked", "refused_measurements", "reset_filter_failed",
               "reset_rejections", "reset_time_gap", "reset_lost")


def formation_context(form) -> dict:
    """What every mode of ``form`` shares: the structure with the formation's robot ids registered, the
    camera (its mount is every follower's), the frame effects, the body radius and the half field of view."""
    from fidtrack.markers.structure import load_structure
    from fidtrack.vision.camera.files import load_camera
    from fidtrack.vision.camera.model import CameraModel

    spec = load_structure(None if form.structure == "default" else form.base / form.structure)
    try:
        spec = spec.with_(robot_ids=tuple(sorted(form.ids)))
    except UsageError as e:
        raise UsageError(f"formation {form.name}: the robot ids do not fit the structure's family ({e})") from None
    cam = CameraModel.default() if form.camera == "default" else load_camera(form.base / form.camera)
    K = cam.K
    half = min(math.atan((K[0, 2] + 0.5) / K[0, 0]), math.atan((cam.width - K[0, 2] - 0.5) / K[0, 0]))
    radius = spec.face_width / (2 * math.sin(math.pi / spec.sides))  # the prism's circumradius
    return {"spec": spec, "camera": cam, "effects": form.effects, "radius": radius, "half_fov": half}


def view_planes(cam) -> np.ndarray:
    """The camera's view cone as four planes through its centre, ``(4, 3)`` inward unit normals in the camera
    frame: a point ``p`` (camera frame, m) is inside when ``planes @ p >= 0`` for all four. The cone holds
    every pixel ray (the image border undistorted, its bounding box in normalised coordinates)."""
    n = 64
    u = np.linspace(-0.5, cam.width - 0.5, n)
    v = np.linspace(-0.5, cam.height - 0.5, n)
    border = np.vstack([np.c_[u, np.full(n, -0.5)], np.c_[u, np.full(n, cam.height - 0.5)],
                        np.c_[np.full(n, -0.5), v], np.c_[np.full(n, cam.width - 0.5), v]])
    xy = cam.pixels_to_normalised(border)
    (x0, y0), (x1, y1) = xy.min(0), xy.max(0)
    planes = np.array([[1.0, 0.0, -x0], [-1.0, 0.0, x1], [0.0, 1.0, -y0], [0.0, -1.0, y1]])
    return planes / np.linalg.norm(planes, axis=1, keepdims=True)


class RenderedFormationSensor:
    """``observe(t, poses, follower, leaders, u) -> {leader: Seen}`` from rendered frames (see the module text).

    Parameters
    ----------
    renderer : fidtrack.render.renderer.SceneRenderer
    ctx : dict
        :func:`formation_context`.
    form : Formation
    mode : str
        ``vision`` (a DUKF per leader) or ``raw`` (no filter).
    """

    def __init__(self, renderer, ctx: dict, form, mode: str):
        from fidtrack.markers.registry import Registry
        from fidtrack.render.effects import CAMERA_LIKE, Effects
        from fidtrack.vision.pipeline import Pipeline

        self.r, self.ctx, self.form, self.mode = renderer, ctx, form, mode
        self.fx = CAMERA_LIKE if ctx["effects"] == "camera-like" else Effects(noise_sigma=0.0, blur_sigma=0.0)
        reg = Registry(ctx["spec"])
        self.pipes = {rid: Pipeline(reg, ctx["camera"], robots=set(form.robot(rid).follows),
                                    filter_name="dukf" if mode == "vision" else None, max_gap_s=form.hold_s,
                                    roi=True)
                      for rid in form.followers}
        self.seconds = dict.fromkeys(("render", "detect", "pose", "filter"), 0.0)
        self.frames = 0
        #: a robot's bounding sphere in its body frame: about the mid-height of its mesh's vertices (body, prism,
        #: faces: every robot's mesh has the same shape), through the farthest one, 1 cm to spare
        from fidtrack.render.meshes import robot_mesh

        pts = np.vstack([p.positions for p in robot_mesh(ctx["spec"], ctx["spec"].robot_ids[0]).primitives])
        self._sphere_c = np.array([0.0, 0.0, (pts[:, 2].min() + pts[:, 2].max()) / 2, 1.0])
        self._sphere_r = float(np.max(np.linalg.norm(pts - self._sphere_c[:3], axis=1))) + 0.01
        self._planes = view_planes(ctx["camera"])
        self.culled = 0
        self.last_frame = {}

    def observe(self, t, poses, follower, leaders, u):
        from fidtrack.vision.formation.simulate import Seen

        k = int(round(t * self.form.rate))
        rng = np.random.default_rng([self.form.seed, MODE_INDEX[self.mode], k, follower])
        t0 = time.perf_counter()
        img = self.render(poses, follower, rng)
        self.seconds["render"] += time.perf_counter() - t0
        self.last_frame[follower] = img
        fr = self.pipes[follower].process(img, t, u)
        tm = fr.timings
        self.seconds["pose"] += tm.get("pose", 0.0)
        self.seconds["filter"] += tm.get("filter", 0.0)
        self.seconds["detect"] += sum(v for key, v in tm.items() if key not in ("pose", "filter"))
        self.frames += 1
        out = {}
        in_frame = tuple(sorted({f.robot_id for f in fr.detections.faces if f.robot_id is not None}))
        for lead in leaders:
            res = fr.robot(lead)
            if res is None:
                out[lead] = Seen(outcome="no measurement" if self.mode == "raw" else "none", in_frame=in_frame)
                continue
            s = Seen(z=res.z, R=res.R, events=list(res.events) + ([f"solve failed: {res.error}"] if res.error else []),
                     in_frame=in_frame)
            if self.mode == "vision":
                s.outcome = "started" if res.started else (res.update.value if res.update is not None else "none")
                if res.filter is not None:
                    s.x, s.w, s.Pw = res.filter.x, res.filter.w, res.filter.Pw
            out[lead] = s
        return out

    def render(self, poses, follower, rng, cull: bool = True) -> np.ndarray:
        """``follower``'s BGR camera frame with every other robot of ``poses`` (``{id: (X, Y, yaw)}``, world) in
        the scene; ``cull``: leave out the robots wholly outside the view (:meth:`_in_view`)."""
        from fidtrack.render.effects import apply_effects
        from fidtrack.render.world import Robot, World
        from fidtrack.vision.geometry.transforms import planar_T

        spec = self.ctx["spec"]
        T_W_F = planar_T(*poses[follower])
        T_C_W = np.linalg.inv(T_W_F @ self.ctx["camera"].T_B_C)
        robots = []
        for rid, p in sorted(poses.items()):
            if rid == follower:
                continue
            T_W_B = planar_T(*p)
            if not cull or self.r.shadows or self._in_view(T_C_W @ T_W_B):
                robots.append(Robot(rid, T_W_B, spec))
            else:
                self.culled += 1
        color, _ = self.r.render_scene(self.r.build_scene(World(robots=tuple(robots), T_W_follower=T_W_F)))
        img = apply_effects(self.r.finish(color), self.fx, rng)
        return np.ascontiguousarray(img[:, :, ::-1])

    def _in_view(self, T_C_B) -> bool:
        """Whether a robot at ``T_C_B`` (its body in the camera frame) may show: its bounding sphere not wholly
        behind the near plane nor beyond one of the view cone's planes (conservative: a sphere near a cone's
        edge is kept)."""
        c = (T_C_B @ self._sphere_c)[:3]
        if c[2] < self.r.near - self._sphere_r:
            return False
        return bool(np.all(self._planes @ c >= -self._sphere_r))

    def counts(self) -> dict:
        """Per follower: the pipeline's counters (:data:`KEPT_COUNTS`) and its ROI counters."""
        out = {}
        for rid, p in self.pipes.items():
            c = p.counts()
            out[str(rid)] = {**{k: c.get(k, 0) for k in KEPT_COUNTS}, "roi": c.get("roi")}
        return out


def run_mode(form, mode: str, progress: bool = False, observer=None) -> dict:
    """One mode of ``form`` (an engine task): its rows, summary, the pipelines' counters and the timings.
    ``progress``: a line on stderr at every tenth of the steps. ``observer``: called ``observer(mode, row)``
    after every step with the step's row (the live view of ``--serve``; it must not modify the row)."""
    from fidtrack.vision.formation.simulate import simulate_formation

    ctx = formation_context(form)
    sensor = None
    t0 = time.perf_counter()
    if mode != "truth":
        from fidtrack.render.renderer import SceneRenderer
        from fidtrack.vision.app.cluster import worker_cached

        cam = ctx["camera"]
        r = worker_cached(("formation-renderer", str(cam.to_dict()), form.supersample),
                          lambda: SceneRenderer(cam, supersample=form.supersample))
        sensor = RenderedFormationSensor(r, ctx, form, mode)
    on_step = None
    if progress or observer is not None:
        import sys

        count = [0]
        tenth = max(1, (form.steps + 1) // 10)

        def on_step(row):
            if observer is not None:
                observer(mode, row)
            count[0] += 1
            if progress and count[0] % tenth == 0:
                print(f"formation {form.name}, {mode}: step {count[0]} of {form.steps + 1} "
                      f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)

    run = simulate_formation(form, mode, sensor, radius=ctx["radius"], half_fov=ctx["half_fov"],
                             T_B_C=ctx["camera"].T_B_C, on_step=on_step)
    wall = time.perf_counter() - t0
    timings = {"wall_s": wall, "steps": len(run.rows)}
    if sensor is not None:
        timings.update({f"{k}_s": v for k, v in sensor.seconds.items()}, frames=sensor.frames,
                       robots_left_out=sensor.culled)
    return {"mode": mode, "rows": run.rows, "summary": run.summary,
            "counts": sensor.counts() if sensor is not None else {}, "timings": timings}


def _mode_task(form, progress, observer, mode):
    return run_mode(form, mode, progress, observer)


#: below these the truth baseline has no error to speak of (a straight path: the truth mode is exact), and a
#: ratio over it says nothing: ``compare`` gives None
TRUTH_FLOOR = {"separation": 1e-6, "bearing": 1e-6}  # m, deg


def compare(form, modes: dict) -> dict:
    """Per follower, each mode's error RMS over the truth baseline's (``vision / truth``, ``raw / truth``); None
    where the truth baseline's RMS is below :data:`TRUTH_FLOOR`."""
    if "truth" not in modes:
        return {}

    def ratio(a, b, what):
        return None if b < TRUTH_FLOOR[what] else a / b

    out = {}
    for rid in form.followers:
        key = str(rid)
        tr = modes["truth"]["followers"][key]
        c = {}
        for m in ("vision", "raw"):
            if m not in modes:
                continue
            s = modes[m]["followers"][key]
            c[m] = {"separation": ratio(s["separation_rmse_m"], tr["separation_rmse_m"], "separation")}
            if "bearing_rmse_deg" in s:
                c[m]["bearing"] = ratio(s["bearing_rmse_deg"], tr["bearing_rmse_deg"], "bearing")
        out[key] = c
    return out


def run_formation(form, out_dir, workers: int = 1, scheduler: str | None = None, progress: bool = False,
                  observer=None) -> dict:
    """Run every mode of ``form`` and write the outputs (docs/formats.md, "formation"); returns the summary
    and the paths written. ``observer(mode, row)``: called after every step (:func:`run_mode`); it runs in
    this process, so not with a Dask cluster (UsageError)."""
    from fidtrack.vision.app.cluster import Engine
    from fidtrack.vision.app.reports.formation import write_formation

    formation_context(form)  # a structure or camera refused here leaves no output folder behind
    from fidtrack.vision.app.cluster import uses_cluster

    if observer is not None and uses_cluster(workers, scheduler):
        raise UsageError("--serve shows the run as it goes in this process: drop --workers/--scheduler")
    out = Path(out_dir)
    got = {}
    t0 = time.perf_counter()
    with Engine(workers, scheduler) as eng:
        if progress:
            import sys

            print(f"formation {form.name}: {len(form.ids)} robots, {form.steps + 1} steps, modes "
                  f"{', '.join(form.modes)} on {eng.n_workers} worker(s)", file=sys.stderr)
        for mode, res in eng.map(_mode_task, list(form.modes), form, progress, observer):
            got[mode] = res
            if progress:
                print(f"formation {form.name}: mode {mode} done ({res['timings']['wall_s']:.0f} s)", file=sys.stderr)
    results = [got[m] for m in form.modes]
    modes = {r["mode"]: r["summary"] for r in results}
    summary = {"formation": form.name, "robots": form.ids, "followers": form.followers,
               "graph": {str(r.id): list(r.follows) for r in form.robots}, "duration_s": form.duration,
               "rate_hz": form.rate, "seed": form.seed, "hold_s": form.hold_s,
               "velocity_window_s": form.velocity_window_s, "skip_s": form.skip_s,
               "modes": modes, "over_truth": compare(form, modes),
               "counts": {r["mode"]: r["counts"] for r in results},
               "timings": {**{r["mode"]: r["timings"] for r in results}, "total_wall_s": time.perf_counter() - t0,
                           "workers": workers if scheduler is None else scheduler}}
    out.mkdir(parents=True, exist_ok=True)
    paths = write_formation(out, form, results, summary)
    return {"summary": summary, **paths}
