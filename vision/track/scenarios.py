"""Tracking scenarios: leader velocity profiles, follower mode, camera rate, noise, dropouts, seed.

Named scenarios (``standard`` and ``steps`` are the tracking issue's):

* ``standard``: v1 = 0.3 m/s, w1 = 0.5 sin(2 pi t / 10) rad/s, 20 s;
* ``steps``: w1 = 0, +0.5, -0.5, +0.2 rad/s, 5 s each;
* ``straight``, ``turn`` (w1 = 0.3), ``s-curve`` (w1 = 0.4 sin(2 pi t / 8)),
  ``stop-and-go`` (v1 = 0.3, 0, 0.4, 0.1 m/s, 4 s each).

A scenario file (YAML) gives the same fields::

    name: mine
    duration: 20
    camera_rate: 30
    leader: [[0, 0.3, 0.0], [5, 0.3, 0.4]]   # piecewise constant (t, v, w) ...
    leader_w_sin: {amplitude: 0.5, period: 10} # ... or a sinusoidal yaw rate (with leader_v)
    leader_v: 0.3
    follower: {separation: 1.0, bearing: 0.0}
    noise: {e: 0.003, alpha: 0.001, theta: 0.003}   # synthetic measurement std (m, rad, rad)
    dropout: 0.0
    outliers: 0.0
    odometry: true            # or dead-reckoning: the filters get (v2, w2) from simulated wheels + gyro
    seed: 0
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

from fidtrack.vision.errors import UsageError


@dataclass(frozen=True)
class Scenario:
    name: str = "standard"
    duration: float = 20.0
    camera_rate: float = 30.0
    pieces: tuple = ()  # ((t, v, w), ...) piecewise constant
    leader_v: float = 0.3
    w_amplitude: float = 0.0
    w_period: float = 10.0
    separation: float = 1.0
    bearing: float = 0.0
    noise: tuple = (0.003, 0.001, 0.003)
    dropout: float = 0.0
    outliers: float = 0.0
    odometry: str = "true"  # "true": filters get the follower's commanded (v2, w2); "dead-reckoning": estimated
    seed: int = 0

    def leader_vw(self, t: float) -> tuple[float, float]:
        if self.pieces:
            v, w = self.pieces[0][1], self.pieces[0][2]
            for t0, pv, pw in self.pieces:
                if t >= t0:
                    v, w = pv, pw
            return float(v), float(w)
        return self.leader_v, self.w_amplitude * math.sin(2 * math.pi * t / self.w_period)

    def start_poses(self):
        """(leader, follower) world poses (X, Y, yaw) at t = 0: the follower at the origin, the leader at the
        commanded separation and bearing."""
        import numpy as np

        return (np.array([self.separation * math.cos(self.bearing), self.separation * math.sin(self.bearing), 0.0]),
                np.zeros(3))

    def change_times(self) -> list[float]:
        return [float(p[0]) for p in self.pieces[1:]]

    def with_(self, **kw) -> "Scenario":
        return replace(self, **kw)


NAMED = {
    "standard": Scenario("standard", w_amplitude=0.5, w_period=10.0),
    "steps": Scenario("steps", pieces=((0, 0.3, 0.0), (5, 0.3, 0.5), (10, 0.3, -0.5), (15, 0.3, 0.2))),
    "straight": Scenario("straight"),
    "turn": Scenario("turn", pieces=((0, 0.3, 0.3),)),
    "s-curve": Scenario("s-curve", w_amplitude=0.4, w_period=8.0),
    "stop-and-go": Scenario("stop-and-go", duration=16.0,
                            pieces=((0, 0.3, 0.0), (4, 0.0, 0.0), (8, 0.4, 0.1), (12, 0.1, 0.0))),
}


#: the keys a scenario file may hold (a misspelt one is an error, never a silent default)
SCENARIO_KEYS = ("name", "duration", "camera_rate", "seed", "leader_v", "leader", "leader_w_sin", "follower",
                 "noise", "dropout", "outliers", "odometry")
FOLLOWER_KEYS = ("separation", "bearing")
NOISE_KEYS = ("e", "alpha", "theta")
W_SIN_KEYS = ("amplitude", "period")


def load_scenario(name_or_path: str) -> Scenario:
    """A named scenario (:data:`NAMED`) or one read from a YAML file (keys: :data:`SCENARIO_KEYS`)."""
    if name_or_path in NAMED:
        return NAMED[name_or_path]
    p = Path(name_or_path)
    if not p.is_file():
        raise UsageError(f"unknown scenario {name_or_path!r}: not one of {', '.join(NAMED)} and not a file")
    from fidtrack.vision.config import check_keys, read_mapping

    d = read_mapping(p, "scenario", empty_ok=True)
    for where, got, known in (("", d, SCENARIO_KEYS), ("follower.", d.get("follower") or {}, FOLLOWER_KEYS),
                              ("noise.", d.get("noise") or {}, NOISE_KEYS),
                              ("leader_w_sin.", d.get("leader_w_sin") or {}, W_SIN_KEYS)):
        if isinstance(got, dict):
            check_keys(sorted(got), known, f"scenario {p}", prefix=where)
    kw = {"name": str(d.get("name", p.stem))}
    try:
        for k in ("duration", "camera_rate", "leader_v", "dropout", "outliers"):
            if k in d:
                kw[k] = float(d[k])
        if "seed" in d:
            kw["seed"] = int(d["seed"])
        if "odometry" in d:
            kw["odometry"] = "true" if d["odometry"] is True else str(d["odometry"])
        if "leader" in d:
            kw["pieces"] = tuple((float(t), float(v), float(w)) for t, v, w in d["leader"])
        if "leader_w_sin" in d:
            kw["w_amplitude"] = float(d["leader_w_sin"]["amplitude"])
            kw["w_period"] = float(d["leader_w_sin"]["period"])
        f = d.get("follower") or {}
        if "separation" in f:
            kw["separation"] = float(f["separation"])
        if "bearing" in f:
            kw["bearing"] = float(f["bearing"])
        if "noise" in d:
            n = d["noise"]
            kw["noise"] = (float(n["e"]), float(n["alpha"]), float(n["theta"]))
    except (TypeError, ValueError, KeyError) as e:
        raise UsageError(f"scenario {p}: bad field ({e})") from None
    sc = Scenario(**kw)
    if sc.odometry not in ("true", "dead-reckoning"):
        raise UsageError(f"scenario {p}: odometry must be true or dead-reckoning, got {sc.odometry!r}")
    if not (sc.duration > 0 and sc.camera_rate > 0 and 0 <= sc.dropout < 1 and 0 <= sc.outliers < 1):
        raise UsageError(f"scenario {p}: duration and camera_rate must be > 0, dropout and outliers in [0, 1)")
    return sc
