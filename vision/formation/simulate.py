"""One formation run: every robot moved step by step, every follower fed by its sensor (docs/formation.md).

Per step ``k`` (``t = k / rate``), robots taken leaders first (:func:`fidtrack.vision.formation.graph.order`):

* a lead robot takes its motion profile's ``(v, w)`` at ``t``;
* a follower observes its leader(s) from its own pose at ``t``, with its own last command ``u = (v2, w2)``
  (the motion since its last frame), in one of three **modes**:

  - ``vision``: the sensor's per-frame pipeline and filter (the application renders the follower's camera
    with every other robot in the scene and runs :class:`fidtrack.vision.pipeline.Pipeline` with a DUKF per
    leader); the controller takes the filter's state ``(e, alpha, theta)`` and its leader-velocity estimate
    ``(v1, w1)`` (feed-forward);
  - ``truth``: the true relative state and the leader's true command (the baseline with perfect sensing);
  - ``raw``: the sensor's measurement ``z`` without a filter, and ``v1`` from consecutive measurements,
    ``v1 = (de/dt + v2 cos alpha) / cos(theta - alpha)`` (``de/dt`` a finite difference; the last value
    when a frame has no measurement);

  with no measurement of a leader in a step, a follower **predicts** (vision: its filter's prediction; raw:
  the last measurement held); once a leader has gone unmeasured for longer than ``hold_s`` (vision: its
  filter is dropped as lost, after the same ``hold_s``) the follower **stops**: it slows at ``stop_decel``
  m/s^2 without turning (:func:`fidtrack.vision.formation.control.slow_down`), and starts again from the
  leader's next measurement. Each stop is an event of the step, with its reason, and is counted;
* every robot then moves over ``1 / rate`` s with its command (exact unicycle arcs).

:func:`simulate_formation` returns the rows (one dict per step: every robot's pose and, per follower, the
truth, measurement, estimate, update outcome, status, control, formation error and line of sight) and
:func:`summarise` the numbers of one mode. No I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fidtrack.vision.formation.control import separation_bearing, separation_separation, slow_down, V_MAX
from fidtrack.vision.formation.model import Formation
from fidtrack.vision.formation.occlusion import camera_xy_yaw, sight
from fidtrack.vision.geometry.transforms import wrap_angle
from fidtrack.vision.track.kinematics import propagate, relative_state, unicycle_step

#: a leader counts as wholly hidden from this fraction of its angular interval on
WHOLLY = 0.999
#: after being wholly hidden, a leader is back in view once this fraction of it is (at least one of the three
#: coded faces a follower sees from behind whole again)
BACK = 0.5


@dataclass
class Seen:
    """What a follower's sensor gives for one leader in one step: the measurement ``z`` (3,) (e12 m, alpha12
    rad, theta12 rad) and its covariance ``R`` (3, 3) or None; the filter's state ``x`` (3,), the leader's
    velocity estimate ``w`` (2,) (m/s, rad/s) and its covariance ``Pw`` (2, 2), or None (no filter now); the
    update's outcome (a word: ``accepted``, ``relocked``, ``gated``, ``no measurement``, ``started``,
    ``none``) and the step's events (filter resets, failed solves, with their reasons); ``in_frame``: every
    robot id the frame's faces were grouped into (the leader and any other robot in view)."""

    z: np.ndarray | None = None
    R: np.ndarray | None = None
    x: np.ndarray | None = None
    w: np.ndarray | None = None
    Pw: np.ndarray | None = None
    outcome: str = "none"
    events: list = field(default_factory=list)
    in_frame: tuple = ()


class LeaderVelocity:
    """A vision-mode follower's relative state and leader velocity across a gap in its leader's measurements.

    The DUKF's leader-velocity estimate ``w = (v1, w1)`` follows each frame closely (its random-walk density
    is set for leaders that change speed in a step), so frame to frame it scatters about the true velocity
    with little correlation (bench/bench_formation_runs.py measures it on assets/formations/occlusion.yaml),
    and the filter's prediction across a gap carries the last frame's error in ``w`` all the way: the
    relative state drifts by that error times the gap's length. While the filter takes measurements the
    follower steers by the filter's own ``(x, w)`` (a mean over past frames would lag a leader whose speed
    changes, and the lag builds up down a chain of followers). While it takes none (the leader hidden, out
    of view, or a measurement gated), with ``window_s > 0`` the follower carries the relative state on from
    the filter's estimate at the last measurement taken, with the filter's motion model
    (:func:`fidtrack.vision.track.kinematics.propagate`, the follower's own command) and ``w_bar``, the mean
    of the filter's estimates over the frames taken in the last ``window_s`` seconds before the gap, each
    weighted by ``1 / diag(Pw)`` over the frame's measured separation variance ``R[0, 0]`` (the estimates of
    a filter still converging from its prior or just re-locked on a manoeuvre, and those of frames whose
    measurement is poorer, as when a robot coming between hides part of the leader, weigh little); it steers
    by that state and ``w_bar``. The window
    starts anew with a new filter. ``window_s = 0``: the filter's own prediction.
    """

    def __init__(self, window_s: float):
        self.window_s = float(window_s)
        self.hist: dict = {}  # key -> [(t, w, weight), ...] of the frames whose measurement was taken
        self.bridge: dict = {}  # key -> the relative state carried across the current gap

    def estimate(self, key, t: float, sn: Seen, u, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(x, w)`` for one follower-leader ``key`` at ``t`` from the sensor's ``sn`` (``sn.x`` not None) and the
        follower's command ``u`` over the last ``dt``."""
        x, w = np.asarray(sn.x, float), np.asarray(sn.w, float)
        if self.window_s <= 0:
            return x, w
        h = self.hist.setdefault(key, [])
        taken = sn.outcome in TAKEN
        if sn.outcome == "started":  # a new filter: the estimates before it are another filter's
            h.clear()
        if taken:  # the window ends at the last frame taken: across a gap it keeps the frames before it
            prec = np.ones(2) if sn.Pw is None else 1.0 / np.diag(np.asarray(sn.Pw, float))
            if sn.R is not None:  # a frame whose measurement is poorer (fewer faces, a face half hidden) weighs less
                prec = prec / float(np.asarray(sn.R, float)[0, 0])
            h.append((t, w, prec))
            while len(h) > 1 and h[0][0] < t - self.window_s + 1e-9:
                h.pop(0)
        if taken or key not in self.bridge:
            self.bridge[key] = x
            return x, w
        w_bar = w
        if h:
            W = np.array([c for _, _, c in h])
            w_bar = np.sum(W * np.array([v for _, v, _ in h]), axis=0) / np.sum(W, axis=0)
        self.bridge[key] = propagate(self.bridge[key], u, w_bar, dt)
        return self.bridge[key], w_bar


@dataclass
class FormationRun:
    """One mode's run: ``rows`` (one per step) and ``summary`` (:func:`summarise`)."""

    mode: str
    rows: list
    summary: dict


def _lst(a, nd=6):
    return None if a is None else [round(float(v), nd) for v in np.ravel(a)]


def true_errors(form: Formation, rid: int, poses: dict) -> dict:
    """The formation error of follower ``rid`` from the true poses: ``separation`` (m) and ``bearing`` (rad)
    against its desired ones (one leader), or ``distances`` (m, two values) of its control point to its
    leaders against the desired ones (two leaders)."""
    r = form.robot(rid)
    if len(r.follows) == 1:
        x = relative_state(poses[r.follows[0]], poses[rid])
        return {"separation": float(x[0] - r.separation), "bearing": float(wrap_angle(x[1] - r.bearing))}
    X, Y, yaw = poses[rid]
    P = np.array([X + r.offset * math.cos(yaw), Y + r.offset * math.sin(yaw)])
    return {"distances": [float(np.hypot(*(np.asarray(poses[lead][:2]) - P)) - d)
                          for lead, d in zip(r.follows, r.distances)]}


def simulate_formation(form: Formation, mode: str, sensor=None, *, radius: float, half_fov: float,
                       T_B_C: np.ndarray, on_step=None) -> FormationRun:
    """Run ``form`` in ``mode`` (``vision``, ``truth`` or ``raw``; see the module text).

    Parameters
    ----------
    sensor : object, optional
        For ``vision`` and ``raw``: ``sensor.observe(t, poses, follower, leaders, u) -> {leader: Seen}``;
        ``poses`` maps every robot id to its world pose (X, Y, yaw) (3,).
    radius : the robots' body radius (m): the line-of-sight discs and the closest approach's reference.
    half_fov : the cameras' horizontal half field of view (rad).
    T_B_C : (4, 4) the followers' camera mount.
    on_step : called ``on_step(row)`` after every step with its row (a progress bar, a live view).
    """
    if mode not in ("vision", "truth", "raw"):
        raise ValueError(f"unknown mode {mode!r}")
    if mode != "truth" and sensor is None:
        raise ValueError(f"mode {mode} needs a sensor")
    dt = 1.0 / form.rate
    poses = form.start_poses()
    order = form.order
    cmd = {rid: (0.0, 0.0) for rid in order}
    last_z: dict = {}  # (follower, leader) -> (t, z) of the last measurement (raw mode)
    v1_fd: dict = {}  # (follower, leader) -> v1 from consecutive measurements (raw mode)
    last_seen = {(rid, lead): 0.0 for rid in form.followers for lead in form.robot(rid).follows}
    stopped = {rid: False for rid in form.followers}
    smooth = LeaderVelocity(form.velocity_window_s)
    rows = []
    for k in range(form.steps + 1):
        t = k * dt
        new = {}
        row = {"k": k, "t": round(t, 9), "poses": {str(r): _lst(poses[r]) for r in order}, "followers": {}}
        for rid in order:
            r = form.robot(rid)
            if not r.follows:
                new[rid] = tuple(float(v) for v in r.motion.vw(t))
                continue
            cam = camera_xy_yaw(poses[rid], T_B_C)
            fr = {"leaders": list(r.follows), "truth": {}, "meas": {}, "est": {}, "outcome": {}, "sight": {},
                  "events": []}
            est = {}
            seen = sensor.observe(t, poses, rid, r.follows, cmd[rid]) if mode != "truth" else {}
            for lead in r.follows:
                x_true = relative_state(poses[lead], poses[rid])
                others = {o: poses[o] for o in order if o not in (rid, lead)}
                s = sight(cam, poses[lead], others, radius, half_fov)
                fr["truth"][str(lead)] = _lst(x_true)
                fr["sight"][str(lead)] = {"hidden": round(s.hidden, 4), "out_of_view": round(s.out_of_view, 4),
                                          "visible": round(s.visible, 4), "occluders": list(s.occluders)}
                if mode == "truth":
                    est[lead] = (x_true, np.array(new[lead]))
                    fr["meas"][str(lead)] = None
                    fr["outcome"][str(lead)] = "truth"
                    last_seen[(rid, lead)] = t
                    continue
                sn = seen.get(lead) or Seen()
                fr["in_frame"] = sorted(set(fr.get("in_frame", [])) | set(sn.in_frame))
                fr["meas"][str(lead)] = _lst(sn.z)
                fr["events"] += [f"robot {lead}: {e}" for e in sn.events]
                if sn.z is not None:
                    last_seen[(rid, lead)] = t
                if mode == "vision":
                    fr["outcome"][str(lead)] = sn.outcome
                    if sn.x is not None:
                        est[lead] = smooth.estimate((rid, lead), t, sn, cmd[rid], dt)
                else:
                    fr["outcome"][str(lead)] = "measured" if sn.z is not None else "no measurement"
                    key = (rid, lead)
                    if sn.z is not None:
                        z = np.asarray(sn.z, float)
                        if key in last_z and abs(last_z[key][0] - (t - dt)) < 1e-9:
                            de = (z[0] - last_z[key][1][0]) / dt
                            c = math.cos(z[2] - z[1])
                            v1_fd[key] = float(np.clip((de + cmd[rid][0] * math.cos(z[1])) / max(c, 0.2),
                                                       -V_MAX, V_MAX))
                        last_z[key] = (t, z)
                    if key in last_z:
                        est[lead] = (last_z[key][1], np.array([v1_fd.get(key, 0.0), 0.0]))
                fr["est"][str(lead)] = None if lead not in est else {"x": _lst(est[lead][0]),
                                                                     "w": _lst(est[lead][1])}
            gaps = [t - last_seen[(rid, lead)] for lead in r.follows]
            lost = [lead for lead, g in zip(r.follows, gaps) if g > form.hold_s + 1e-9 or lead not in est]
            if lost:
                if not stopped[rid]:
                    why = "; ".join(f"robot {lead} not measured for {t - last_seen[(rid, lead)]:.3g} s (limit "
                                    f"{form.hold_s:g} s)" if lead in est or t > 0 else f"robot {lead} not seen yet"
                                    for lead in lost)
                    fr["events"].append(f"stopping: {why}")
                stopped[rid] = True
                status = "stopped"
                v2, w2 = slow_down(cmd[rid][0], form.stop_decel, dt)
            else:
                if stopped[rid]:
                    fr["events"].append("resuming: the leader is measured again")
                stopped[rid] = False
                status = "tracking" if max(gaps) <= 1e-9 else "predicting"
                if len(r.follows) == 1:
                    x, w = est[r.follows[0]]
                    v2, w2 = separation_bearing(x, w, r.separation, r.bearing)
                else:
                    (x1, w1), (x2, w2_) = est[r.follows[0]], est[r.follows[1]]
                    v2, w2 = separation_separation(x1, w1, x2, w2_, r.distances, r.offset)
            new[rid] = (float(v2), float(w2))
            fr["status"] = status
            fr["control"] = _lst(new[rid])
            fr["error"] = {k_: (round(v, 6) if not isinstance(v, list) else _lst(v))
                           for k_, v in true_errors(form, rid, poses).items()}
            row["followers"][str(rid)] = fr
        rows.append(row)
        for rid in order:
            poses[rid] = unicycle_step(poses[rid], *new[rid], dt)
        cmd = new
        if on_step is not None:
            on_step(row)
    return FormationRun(mode, rows, summarise(form, rows, mode, radius))


#: the outcomes that took a measurement of the leader (vision: the filter's update; raw; truth); the live
#: view's counters (vision/app/view/server.py) import it
TAKEN = ("accepted", "relocked", "started", "measured", "truth")


def _runs(mask):
    """(start, end) index pairs of the maximal runs of True in ``mask`` (end exclusive)."""
    out, start = [], None
    for i, m in enumerate(mask):
        if m and start is None:
            start = i
        if not m and start is not None:
            out.append((start, i))
            start = None
    if start is not None:
        out.append((start, len(mask)))
    return out


def _rms(x):
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")


def summarise(form: Formation, rows: list, mode: str, radius: float) -> dict:
    """One mode's numbers (docs/formats.md, "formation summary"): per follower the formation error RMS after
    ``skip_s`` (separation m and bearing deg, or the two distances' m), the frames its leader was measured,
    the longest time without a measurement, the occlusions of its leader (geometric, :mod:`.occlusion`:
    intervals with part of it hidden, and wholly hidden) with, for each wholly hidden one, the re-lock (frames
    from the leader's return to view, half of it unhidden (:data:`BACK`), to the next measurement taken; 0 when
    taken before) and the separation error's RMS from its start to that return over the steady one (after
    ``skip_s``, before any leader is first hidden), its stops; the closest approach of any two robots against the body diameter; and, for each link whose
    leader itself follows, the error RMS against its leader's (string stability)."""
    dt = 1.0 / form.rate
    ts = np.array([r["t"] for r in rows])
    late = ts > form.skip_s
    out = {"mode": mode, "followers": {}}
    for rid in form.followers:
        r = form.robot(rid)
        fr = [row["followers"][str(rid)] for row in rows]
        s = {"leaders": list(r.follows), "control": r.control, "depth": form.depth[rid]}
        if len(r.follows) == 1:
            sep = np.array([f["error"]["separation"] for f in fr])
            brg = np.array([f["error"]["bearing"] for f in fr])
            s["separation_rmse_m"] = _rms(sep[late])
            s["bearing_rmse_deg"] = math.degrees(_rms(brg[late]))
            s["separation_max_m"] = float(np.max(np.abs(sep[late])))
        else:
            dd = np.array([f["error"]["distances"] for f in fr])
            s["distance_rmse_m"] = _rms(dd[late])
            s["separation_rmse_m"] = s["distance_rmse_m"]
        sep_err = (np.array([f["error"]["separation"] for f in fr]) if len(r.follows) == 1 else
                   np.array([np.sqrt(np.mean(np.square(f["error"]["distances"]))) for f in fr]))
        hid_any = np.array([any(v["hidden"] > 0 for v in f["sight"].values()) for f in fr])
        first = int(np.argmax(hid_any)) if hid_any.any() else len(fr)
        steady = late & (np.arange(len(fr)) < first)  # after skip_s, before any leader is first (part) hidden
        s["steady_separation_rms_m"] = _rms(sep_err[steady]) if steady.any() else _rms(sep_err[late & ~hid_any])
        lead_stats = {}
        for lead in r.follows:
            key = str(lead)
            meas = np.array([f["outcome"][key] in TAKEN for f in fr])
            gaps = [(b - a) for a, b in _runs(~meas)]
            hidden = np.array([f["sight"][key]["hidden"] for f in fr])
            visible = np.array([f["sight"][key]["visible"] for f in fr])
            occl = []
            for a, b in _runs(hidden > 0):
                occl.append({"t0": float(ts[a]), "t1": float(ts[b - 1]), "duration_s": float((b - a) * dt),
                             "max_hidden": float(hidden[a:b].max()),
                             "occluders": sorted({o for f in fr[a:b] for o in f["sight"][key]["occluders"]})})
            wholly = []
            for a, b in _runs(hidden >= WHOLLY):
                back = next((i for i in range(b, len(fr)) if visible[i] >= BACK), None)
                relock = None
                if back is not None and mode != "truth":
                    got = next((i for i in range(a, len(fr)) if meas[i] and i >= b), None)
                    relock = None if got is None else max(0, got - back)
                end = len(fr) if back is None else back
                during = _rms(sep_err[a:end])
                wholly.append({"t0": float(ts[a]), "t1": float(ts[b - 1]), "duration_s": float((b - a) * dt),
                               "back_in_view_t": None if back is None else float(ts[back]),
                               "relock_frames": relock, "separation_rms_m": during,
                               "separation_over_steady": during / max(s["steady_separation_rms_m"], 1e-12),
                               "stopped": any(f["status"] == "stopped" for f in fr[a:end])})
            lead_stats[key] = {"frames": len(fr), "measured_frames": int(meas.sum()),
                               "longest_gap_s": float(max(gaps, default=0) * dt),
                               "occlusions": len(occl), "wholly_hidden": len(wholly),
                               "occlusion_events": occl, "hidden_events": wholly}
        s["leaders_seen"] = lead_stats
        s["longest_gap_s"] = max(v["longest_gap_s"] for v in lead_stats.values())
        s["occlusions"] = sum(v["occlusions"] for v in lead_stats.values())
        s["wholly_hidden"] = sum(v["wholly_hidden"] for v in lead_stats.values())
        status = [f["status"] for f in fr]
        s["status_frames"] = {k: status.count(k) for k in ("tracking", "predicting", "stopped")}
        s["stops"] = [{"t": float(ts[i]), "reason": e} for i, f in enumerate(fr) for e in f["events"]
                      if e.startswith("stopping")]
        s["events"] = sum(len(f["events"]) for f in fr)
        out["followers"][str(rid)] = s
    # the closest approach of any two robots
    ids = form.order
    P = np.array([[row["poses"][str(r)][:2] for r in ids] for row in rows])  # (steps, N, 2)
    best = (math.inf, None, None)
    for i in range(len(ids)):
        for j in range(i + 1, len(ids)):
            d = np.hypot(*(P[:, i] - P[:, j]).T)
            m = int(np.argmin(d))
            if d[m] < best[0]:
                best = (float(d[m]), [ids[i], ids[j]], float(ts[m]))
    out["closest_approach"] = {"distance_m": best[0], "robots": best[1], "t": best[2], "body_diameter_m": 2 * radius,
                               "clear": bool(best[0] > 2 * radius)}
    # string stability: each link's error RMS against its leader's link (followers of one leader that follows)
    links = []
    for rid in form.followers:
        r = form.robot(rid)
        if len(r.follows) == 1 and form.robot(r.follows[0]).follows:
            a, b = out["followers"][str(rid)], out["followers"][str(r.follows[0])]
            links.append({"follower": rid, "leader": r.follows[0],
                          "separation_ratio": a["separation_rmse_m"] / max(b["separation_rmse_m"], 1e-12),
                          "bearing_ratio": (a.get("bearing_rmse_deg", math.nan)
                                            / max(b.get("bearing_rmse_deg", math.nan), 1e-12))})
    out["string_stability"] = links
    return out
